#!/usr/bin/env bash
# Set up (with the test tools) and run every test. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
DCMOTOR_TEST=1 bash scripts/setup_venv.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST   # tests never discover beyond this machine
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-77}        # the ROS tests pick their own per test
export OPENBLAS_NUM_THREADS=1
export MPLBACKEND=Agg
exec .venv/bin/python -m pytest -p no:cacheprovider "$@"
