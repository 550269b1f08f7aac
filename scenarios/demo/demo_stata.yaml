# Demo on a real map: the MIT Stata basement (stata_basement, MIT racecar simulator), following the
# left wall at 1.0 m at 0.7 m/s, on the single-track dynamic model (tyre slip, f1tenth profile) as
# the real suite. The car drives east along the bottom corridor to its end (the east edge of the
# map), turns round there and drives the corridor back westward. In lockstep it drives 100 s clean
# (tests/test_demo_route.py); at ~104 s, on the way back west, it turns toward the wall of a junction
# near (0, 0.4) and the safety controller stops it there.
# No start, side, distance and speed tried (~800 runs on building_31 and both Stata maps) gives a
# clean lap of a corridor loop: every route meets a pocket or junction (here near (-18, 9),
# (-47, 33), (-59, 34)) where the follower turns in and is held.
# `./run.sh` runs this demo: with auto_reset the car restarts from the start pose 5 s after the run
# ends (or safety holds it), so it keeps driving until stopped. Not part of any evaluation suite
# (kept out of scenarios/*.yaml, whose files are checked as the report tasks at 0.6 m).
name: demo_stata
description: follow the left wall through the Stata basement for 150 s
map: stata_basement
start: {x: -18.46, y: -2.06, yaw: -0.013}
side: left
desired_distance: 1.0
speed: 0.7
end:
  time_limit: 150.0
clock: realtime
vehicle: {model: single_track, profile: f1tenth}
seed: 0
params:
  sim_bridge: {auto_reset: 5.0}
