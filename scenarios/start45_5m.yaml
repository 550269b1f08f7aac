# Report task 2: start at 45 deg to the wall, recover, then follow it straight for 5 m.
# building_31, the south wall of the big room on the car's left; the car starts 0.6 m from it
# with its nose turned 45 deg away from the wall (yaw 3 pi / 4: heading north-west).
name: start45_5m
description: start at 45 deg to building 31's south wall (nose away from it), then 5 m straight
map: building_31
start: {x: 6.0, y: -5.4, yaw_deg: 135.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  distance: 6.0
  time_limit: 20.0
seed: 0
