#!/usr/bin/env bash
# Export a trained run for deployment (TorchScript + ONNX + policy.json + parity report, docs/export.md):
#   bash to_jit.sh <expid> [checkpoint] [--steps N] [--envs N] [--out DIR]
# Writes logs/<expid>/exported/. Exit codes: 0 exported, 1 parity check failed, 2 bad input.
set -euo pipefail
cd "$(dirname "$0")"
if [ $# -lt 1 ] || [ "$1" = "-h" ] || [ "$1" = "--help" ]; then
  echo "usage: bash to_jit.sh <expid> [checkpoint] [--steps N] [--envs N] [--out DIR]" >&2
  [ $# -lt 1 ] && exit 2 || exit 0
fi
[ -x .venv/bin/python ] || bash scripts/bootstrap.sh
exec .venv/bin/python -m twist_lmo.export "$@"
