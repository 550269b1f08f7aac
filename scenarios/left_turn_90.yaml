# Report task 4: a 90 deg left turn where the followed wall turns away, as when entering a room
# from a corridor. generated/corridor_to_room: a 1.6 m corridor east along y 2.2..3.8 opening at
# x = 8 into a room (x 8..14.5, y 0.5..9.5). The left wall (y = 3.8) ends at the doorway corner
# (8, 3.8) and continues north as the room's west wall x = 8; the 0.6 m line is then x = 8.6.
name: left_turn_90
description: 90 deg left turn round the outside corner where a corridor opens into a room
map: generated/corridor_to_room
start: {x: 2.0, y: 3.2, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 8.6, y: 7.5, radius: 0.7}
  time_limit: 30.0
seed: 0
