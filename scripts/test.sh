#!/usr/bin/env bash
# The whole test suite. Installs what it needs into ./.venv first.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-venv.sh
source scripts/ros-env.sh
if [ $# -eq 0 ]; then
  echo "[test] the whole suite: about 1250 tests, 16-17 minutes on 2 cores (a dot per test)" >&2
fi
exec .venv/bin/python -m pytest -q "$@"
