# Recovery (issue #16 item 3): a 0.9 m round bin stands against the followed (left) wall of
# generated/straight_corridor (walls at y = 1 and y = 3). The car swerves round it, turns back to
# the wall too steeply and safety holds it nose to the wall at x = 9.3: at a standstill the wall
# stays inside the box, so without recovery the hold lasts until the time limit (a terminal hold).
# With recovery it backs 1 m out along the path it drove, hands back to autonomy, and follows the
# wall on to the goal. Noise off: the hold is a knife edge (with the LiDAR's noise most seeds pass
# without one), and the test wants this one.
name: bin_pocket
description: a bin against the followed wall; held nose to the wall after swerving round it, recovery backs out
map: generated/straight_corridor
start: {x: 1.5, y: 2.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 15.0, y: 2.4, radius: 0.6}
  time_limit: 40.0
obstacles:
  - {kind: post, name: bin, x: 8.0, y: 2.55, radius: 0.45}
seed: 0
