# Recovery that must make a different choice (issue #16 item 3: "turns, and seeks the wall again").
# The Stata basement's bottom corridor, driven west following the left (south) wall at 1.0 m: the
# south wall is 3.6 m away behind a row of slanted benches, and near (0, 0.4) the follower takes the
# north wall ahead for a concave corner and turns right into it, where safety holds it nose to the
# wall (the live demo's hold at ~104 s, scenarios/demo/demo_stata.yaml). Backing out restores the
# heading it came with, so a plain retry makes the same turn into the same hold, however far it
# backs (1, 2, 3 m: held three times, then recovery gives up). The second attempt hands back with
# choice pass_corner: autonomy follows the south wall past the place, and reaches the goal west of
# it.
name: stata_junction
description: the follower keeps turning into the same wall; after a plain retry, recovery asks it to pass the corner
map: stata_basement
start: {x: 4.0, y: -0.9, yaw: -2.93}
side: left
desired_distance: 1.0
speed: 0.7
end:
  reach: {x: -6.0, y: -1.5, radius: 1.5}
  time_limit: 45.0
vehicle: {model: single_track, profile: f1tenth}
seed: 0
