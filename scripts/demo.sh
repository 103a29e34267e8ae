#!/usr/bin/env bash
# The main job: sets up .venv on a fresh machine, starts the node set on
# simulated axes (orthoglide unless told otherwise) and runs the demo part
# program, showing progress and the summary.
#   bash scripts/demo.sh                          # orthoglide
#   bash scripts/demo.sh --architecture biglide1  # or biglide2
#   bash scripts/demo.sh --run my_part.nc         # another program
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh
source scripts/ros_env.sh
mkdir -p out
exec .venv/bin/pkm-bringup --architecture orthoglide --run examples/demo_part.nc \
  --send-args "--plot out/demo_run.png" "$@"
