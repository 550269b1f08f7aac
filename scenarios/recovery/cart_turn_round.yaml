# Recovery (issue #16 items 3 and 5): the world of cart_dead_end.yaml (a 1 m deep cart against the
# followed left wall of generated/straight_corridor, a gap the wall follower cannot thread), with
# recovery's defaults. After three recoveries (backing 1, 2, 3 m) recovery turns the car round in
# full-lock legs on ground the LiDAR has seen free, and the wall follower takes the wall across
# the way back to the goal near the start: the way on from a dead end is the way it came.
name: cart_turn_round
description: the cart's dead end again; after three recoveries the car turns round and follows the other wall back
map: generated/straight_corridor
start: {x: 1.5, y: 2.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 3.0, y: 1.6, radius: 0.6}
  time_limit: 60.0
obstacles:
  - {kind: box, name: cart, x: 8.0, y: 2.5, length: 0.6, width: 1.0}
seed: 0
