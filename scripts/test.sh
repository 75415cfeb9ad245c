#!/usr/bin/env bash
# The project's one test command: bootstrap the venv, then run the whole pytest suite.
# pytest's exit code 5 ("no tests ran") is turned into a failure.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh || exit 1
.venv/bin/python -m pytest -q "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "error: pytest collected no tests" >&2
  exit 1
fi
exit "$rc"
