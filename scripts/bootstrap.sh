#!/usr/bin/env bash
# Create (or reuse) .venv and install twist_lmo into it. Needs only python3 (3.11) on PATH.
# torch==2.13.0 is installed first where no torch is present: it is the CPU wheel on this machine class, while a
# bare or ranged torch could pull a multi-GB CUDA build. A venv that already has a torch keeps it.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
VPY=.venv/bin/python
if ! "$VPY" -c "import torch" >/dev/null 2>&1; then
  "$VPY" -m pip install -q --upgrade pip
  "$VPY" -m pip install -q torch==2.13.0
fi
stamp=.venv/.twist_lmo_installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  "$VPY" -m pip install -q -e ".[test]"
  touch "$stamp"
fi
