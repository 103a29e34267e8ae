#!/usr/bin/env bash
# The main job: sets up .venv on a fresh machine, starts the node set on
# simulated axes (orthoglide unless told otherwise) and runs the 3-axis demo
# part (examples/pocket_3axis.ngc: two pockets at two depths, helical
# entries, a tool change) as a part program on tool_program, showing the
# state and line as it runs and the summary with the time per feed and the
# Z moves. The pauses (the tool changes) resume by themselves after 1 s
# (--auto-resume); without it pkm-send waits for `pkm-ctl resume`.
#   bash scripts/demo.sh                          # orthoglide
#   bash scripts/demo.sh --architecture biglide1  # or biglide2
#   bash scripts/demo.sh --run my_part.nc         # another program
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_venv.sh
source scripts/ros_env.sh
exec .venv/bin/pkm-bringup --architecture orthoglide --run examples/pocket_3axis.ngc \
  --send-args "--auto-resume 1" "$@"
