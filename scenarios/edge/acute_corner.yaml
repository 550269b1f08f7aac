# Edge: an acute corner (the outer walls meet at 45 deg): a 135 deg right turn following the left
# wall. generated/acute_corner: east along y 5.5..7.5 to x = 9.5, then south-west (heading -135 deg).
# The goal is 0.6 m inside the left wall, 6 m down the second leg.
name: acute_corner
description: 135 deg right turn round an acute corner, left wall at 0.6 m
map: generated/acute_corner
start: {x: 2.0, y: 6.9, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 5.54, y: 1.98, radius: 0.8}
  time_limit: 40.0
seed: 0
