#!/usr/bin/env bash
# Set up (first time) and run the whole distributed stack on the simulator.
# Dashboard: http://127.0.0.1:8080   Stop: Ctrl-C.
# With no arguments: the Stata basement demo (scenarios/demo/demo_stata.yaml), which restarts from
# its start pose after each 150 s run, so the car keeps driving. With arguments: `wallfollow up ARGS`.
set -euo pipefail
cd "$(dirname "$0")"
./scripts/setup.sh
if [ "$#" -eq 0 ]; then
  set -- --scenario scenarios/demo/demo_stata.yaml
fi
exec .venv/bin/wallfollow up "$@"
