# Edge: two 2 cm chair legs stand in the path (thinner than a map cell; the LiDAR sees them
# analytically). Expected: a safety stop in front of them, no collision. With recovery (issue #16)
# the car backs out (1, 2, then 3 m) and autonomy drives in again three times, each time stopped by
# safety; then recovery gives up (at 31.9 s) and safety holds the car. The time limit went from
# 15 s to 40 s so that the run still ends held by safety.
name: chair_legs_in_path
description: 2 cm chair legs in the path; stop, no collision
map: generated/straight_corridor
start: {x: 1.5, y: 2.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 15.0, y: 2.4, radius: 0.6}
  time_limit: 40.0
obstacles:
  - {kind: post, name: chair leg 1, x: 8.0, y: 2.33, radius: 0.01}
  - {kind: post, name: chair leg 2, x: 8.0, y: 2.47, radius: 0.01}
seed: 0
