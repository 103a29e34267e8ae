#!/usr/bin/env bash
# The test command: sets up .venv on a fresh machine, then runs the whole
# suite (unit, node and end-to-end tests) in a ROS domain of its own.
# Extra arguments go to pytest, e.g. scripts/test.sh -k guard.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh
source scripts/ros_env.sh
echo "ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_LOG_DIR=$ROS_LOG_DIR"
exec .venv/bin/python -m pytest test -q -p no:cacheprovider --durations=30 "$@"
