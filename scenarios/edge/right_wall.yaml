# Edge: follow the right wall (y = 1 in generated/straight_corridor) at 0.6 m.
name: right_wall
description: straight corridor, right wall followed at 0.6 m
map: generated/straight_corridor
start: {x: 1.5, y: 1.6, yaw: 0.0}
side: right
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 15.0, y: 1.6, radius: 0.6}
  time_limit: 25.0
seed: 0
