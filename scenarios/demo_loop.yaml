# Demo: the report's lap course (generated/loop, outer wall on the left at 0.6 m) with no end
# condition but a day-long time limit, so `./run.sh --scenario scenarios/demo_loop.yaml` laps until
# stopped. Not part of any evaluation suite.
name: demo_loop
description: lap the generated ring corridor until stopped
map: generated/loop
start: {x: 3.0, y: 6.6, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.5
end:
  time_limit: 86400.0
clock: realtime
seed: 0
