# Edge: an obtuse corner (the outer walls meet at 135 deg): a 45 deg right turn following the left
# wall. generated/obtuse_corner: east along y 7..9 to x = 8.5, then south-east (heading -45 deg).
name: obtuse_corner
description: 45 deg right turn round an obtuse corner, left wall at 0.6 m
map: generated/obtuse_corner
start: {x: 2.0, y: 8.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 13.73, y: 3.33, radius: 0.8}
  time_limit: 40.0
seed: 0
