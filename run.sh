#!/usr/bin/env bash
# Set up (first time) and run the whole distributed stack on the simulator.
# Dashboard: http://127.0.0.1:8080   Stop: Ctrl-C.   Extra arguments go to `wallfollow up`.
set -euo pipefail
cd "$(dirname "$0")"
./scripts/setup.sh
exec .venv/bin/wallfollow up "$@"
