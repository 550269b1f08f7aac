# Edge: a 0.9 m doorway in the followed (left) wall opening into a room: the report's car could
# dive into such doorways; ours passes it and keeps following the corridor wall.
# generated/doorway: walls at y = 1 and y = 3, the doorway at x 8.0..8.9 in the y = 3 wall.
name: doorway
description: pass a doorway in the followed wall without diving in
map: generated/doorway
start: {x: 1.5, y: 2.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 15.0, y: 2.4, radius: 0.6}
  time_limit: 25.0
seed: 0
