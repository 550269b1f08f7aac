# Edge: the report's right turn at 3 m/s. Report task 3 is: a 90 deg right turn. generated/l_corner_right: a 2 m corridor east along
# y 7..9 that turns south along x 8..10. The followed left wall (y = 9) meets the corridor's end
# wall (x = 10) in an inside corner, so the car must turn right; after the turn the left wall is
# x = 10 and the 0.6 m line is x = 9.4.
name: right_turn_3mps
description: the 90 deg right turn at 3 m/s
map: generated/l_corner_right
start: {x: 2.0, y: 8.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 3.0
end:
  reach: {x: 9.4, y: 3.0, radius: 0.6}
  time_limit: 30.0
seed: 0
