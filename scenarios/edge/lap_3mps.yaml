# Edge: the report's lap at 3 m/s. Report task 5 is: a full lap of about 26 m. generated/loop: a 1.6 m ring corridor round a 6 x 3 m
# block, driven clockwise with the outer wall on the left; 0.6 m inside the outer wall the path is
# an 8 x 5 m rectangle (26 m) with four right-turn inside corners. The lap ends back at the start
# (after at least 20 m of travel).
name: lap_26m_3mps
description: the full lap at 3 m/s
map: generated/loop
start: {x: 3.0, y: 6.6, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 3.0
end:
  reach: {x: 3.0, y: 6.6, radius: 0.6}
  min_distance: 20.0
  time_limit: 60.0
seed: 0
