# Report task 1: follow the left wall at 0.6 m along a straight wall for 5 m.
# building_31, the long south wall of the big room (the stack's default start): the car starts
# 0.65 m from the wall heading west (yaw pi) and must cover 5 m of travel.
name: straight_5m
description: straight 5 m along the south wall of building 31's big room, left wall at 0.6 m
map: building_31
start: {x: 6.0, y: -5.35, yaw: 3.14159}
side: left
desired_distance: 0.6
speed: 1.0
end:
  distance: 5.0
  time_limit: 15.0
seed: 0
