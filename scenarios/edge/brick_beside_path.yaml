# Edge: a brick lies beside the path (by the right wall, 1.1 m from the path): the safety box must
# not fire and the car passes. generated/straight_corridor, left wall y = 3, path y = 2.4.
name: brick_beside_path
description: a brick beside the path; the car passes without stopping
map: generated/straight_corridor
start: {x: 1.5, y: 2.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 15.0, y: 2.4, radius: 0.6}
  time_limit: 25.0
obstacles:
  - {kind: box, name: brick, x: 8.0, y: 1.3, yaw: 0.0, length: 0.2, width: 0.1}
seed: 0
