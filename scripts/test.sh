#!/usr/bin/env bash
# The whole test suite. Installs what it needs into ./.venv first.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-venv.sh
source scripts/ros-env.sh
exec .venv/bin/python -m pytest -q "$@"
