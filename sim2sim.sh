#!/usr/bin/env bash
# sim2sim: bash sim2sim.sh [<expid | exported-dir>] [--suite PATH] [--realtime] [--mjcf PATH] [--backend onnx|jit] ...
# With no argument: the shipped pretrained controller (assets/pretrained) through lmo_basic — the demo.
# Starts Redis (or uses $REDIS_URL), the MuJoCo sim server and the command server, runs the suites, writes
# logs/<expid>/sim2sim/<run>/report.{md,json}; exit 0 = all scenarios passed, 1 = some failed, 2 = error.
# Options: python -m twist_lmo.sim2sim.run --help
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
cd "$here"
[ -x .venv/bin/python ] || bash scripts/bootstrap.sh
if [ $# -eq 0 ]; then
  set -- assets/pretrained --suite cfg/suites/lmo_basic.yaml --out "logs/pretrained/sim2sim/demo-$(date +%Y%m%d-%H%M%S)"
fi
exec .venv/bin/python -m twist_lmo.sim2sim.run "$@"
