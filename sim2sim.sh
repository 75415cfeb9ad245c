#!/usr/bin/env bash
# sim2sim: bash sim2sim.sh <expid | exported-dir> [--suite PATH] [--realtime] [--mjcf PATH] [--backend onnx|jit] ...
# Starts Redis (or uses $REDIS_URL), the MuJoCo sim server and the command server, runs the suites, writes
# logs/<expid>/sim2sim/<run>/report.{md,json}; exit 0 = all scenarios passed, 1 = some failed, 2 = error.
# Options: python -m twist_lmo.sim2sim.run --help
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
py="${PYTHON:-$here/.venv/bin/python}"
[ -x "$py" ] || py="$(command -v python3)"
cd "$here"
exec "$py" -m twist_lmo.sim2sim.run "$@"
