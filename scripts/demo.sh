#!/usr/bin/env bash
# The main job: set up, then run simulator + observer, print the error, write a plot.
# Usage: bash scripts/demo.sh [--config NAME_OR_FILE] [--duration S] [--out DIR]
# --config and --out are taken relative to the folder you run it from.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
bash "$ROOT/scripts/setup_venv.sh"
# DDS discovery stays on this machine unless you chose otherwise
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1}
exec "$ROOT/.venv/bin/python" -m dcmotor_observer.entry demo "$@"
