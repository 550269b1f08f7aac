# Edge: start in open space, 5-6 m from any wall (middle of building 31's big room), heading north
# with the west wall to be found on the left. The car must seek a wall, then follow it.
name: open_space_start
description: start in the middle of a big room, no wall in reach; seek, then follow the left wall
map: building_31
start: {x: 0.5, y: 3.0, yaw_deg: 90.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  distance: 20.0
  time_limit: 45.0
seed: 0
