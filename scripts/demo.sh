#!/usr/bin/env bash
# The main job: replay the shipped sample data through the driver and estimator
# nodes and show the trajectory, its errors and a plot. Installs what it needs first.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup-venv.sh
source scripts/ros-env.sh
exec .venv/bin/imu-position demo "$@"
