#!/usr/bin/env bash
# Train the deployable student from a teacher run:
#   bash train_student.sh <expid> <teacher_expid> [device] [key=value ...] [--fresh]
# Re-running an existing expid resumes it. Config: cfg/student.yaml; see python -m twist_lmo.student --help.
set -euo pipefail
cd "$(dirname "$0")"
if [ "$#" -lt 2 ]; then
    echo "usage: bash train_student.sh <expid> <teacher_expid> [device] [key=value ...] [--fresh]" >&2
    exit 2
fi
[ -x .venv/bin/python ] || bash scripts/bootstrap.sh
exec .venv/bin/python -m twist_lmo.student "$@"
