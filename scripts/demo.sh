#!/usr/bin/env bash
# The main job: set up, then run simulator + observer, print the error, write a plot.
# Usage: bash scripts/demo.sh [--config NAME_OR_FILE] [--duration S] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh
# DDS discovery stays on this machine unless you chose otherwise
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}
exec .venv/bin/python -m dcmotor_observer.nodes.demo "$@"
