# Not one of the report's tasks: an example of every obstacle kind, for the safety controller.
# generated/straight_corridor (walls at y = 1 and y = 3); the car follows the left wall at 0.6 m
# (y = 2.4). Two 2 cm chair legs stand beside the path, a brick lies across it at x = 12, and a
# foot steps into the path once the car has travelled 2 m and out again 2 s later. Noise and
# dropouts on. Safety should stop for the foot, drive on once it has gone, and then stop in front
# of the brick, which blocks the corridor; recovery backs out and autonomy drives in again until
# the time limit (recovery would give up after its third attempt, later): the run ends at the time limit.
name: obstacles_corridor
description: chair legs beside the path, a foot stepping in after 2 m, a brick across the path
map: generated/straight_corridor
start: {x: 1.5, y: 2.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 14.0, y: 2.4, radius: 0.5}
  time_limit: 25.0
obstacles:
  - {kind: post, name: chair leg 1, x: 6.0, y: 1.6, radius: 0.01}
  - {kind: post, name: chair leg 2, x: 6.4, y: 1.6, radius: 0.01}
  - {kind: moving, name: foot, start: [5.5, 1.3], end: [5.5, 2.4], speed: 0.8, at_distance: 2.0, hold: 2.0, radius: 0.06}
  - {kind: box, name: brick, x: 12.0, y: 2.4, yaw: 1.5708, length: 0.2, width: 0.1}
lidar: {profile: ust10lx, noise_std: 0.01, dropout: 0.01}
seed: 7
