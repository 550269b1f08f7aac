# Edge: a block sticks 0.3 m out of the followed wall (less than the desired 0.6 m): the report's
# first failure case. The car must pass it without touching it. generated/straight_corridor: walls
# at y = 1 and y = 3; the left wall is y = 3, the block spans y 2.7..3.0 at x 7.8..8.2.
name: protrusion
description: a 0.3 m protrusion from the followed wall, shallower than the desired distance
map: generated/straight_corridor
start: {x: 1.5, y: 2.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 15.0, y: 2.4, radius: 0.6}
  time_limit: 25.0
obstacles:
  - {kind: box, name: protrusion, x: 8.0, y: 2.85, length: 0.4, width: 0.3}
seed: 0
