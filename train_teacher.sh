#!/usr/bin/env bash
# Train the LMO teacher: bash train_teacher.sh <expid> [device] [key=value ...] [--fresh]
# Re-running an existing expid resumes from its latest checkpoint. Config: cfg/teacher.yaml (+ cfg/env.yaml).
set -euo pipefail
cd "$(dirname "$0")"
if [ $# -lt 1 ]; then
  echo "usage: bash train_teacher.sh <expid> [cpu|cuda:0] [key=value ...] [--fresh]" >&2
  exit 2
fi
[ -x .venv/bin/python ] || bash scripts/bootstrap.sh
exec .venv/bin/python -m twist_lmo.train "$@"
