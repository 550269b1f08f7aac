# Edge: a foot steps into the path 0.5 m ahead of the car's front (the report's dynamic obstacle)
# and out again 1 s later. It is triggered once the car has travelled 4 m and moves at 4 m/s from
# beside the path onto it, landing 0.5 m ahead of the bumper. Expected: a safety stop, no
# collision, and once the foot is gone the car drives on to the goal.
name: foot_steps_in
description: a foot steps in 0.5 m ahead and out 1 s later; stop, no collision, then on to the end
map: generated/straight_corridor
start: {x: 1.5, y: 2.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 15.0, y: 2.4, radius: 0.6}
  time_limit: 20.0
obstacles:
  - {kind: moving, name: foot, start: [6.74, 1.2], end: [6.74, 2.4], speed: 4.0, at_distance: 4.0, radius: 0.06, hold: 1.0}
seed: 0
