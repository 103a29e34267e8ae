#!/usr/bin/env bash
# Create .venv (if needed) and install pkm_control with its test, plot and record
# extras into it. Idempotent: re-installs only when setup.py, package.xml or
# this script changed.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
stamp=.venv/.pkm_control_installed
want=$(cat setup.py package.xml scripts/setup_venv.sh | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  # uv resolves and unpacks in parallel: on a fresh 2-core machine it installs
  # the ROS wheels in about a third of pip's time (34 s against 101 s,
  # measured with empty caches).  pip stays the fallback.
  # uv reads no pip.conf: the platform's certificate store instead (a host
  # behind a TLS proxy has its CA there, as pip has it from its config).
  if .venv/bin/python -m pip install --quiet uv 2>/dev/null &&
     UV_SYSTEM_CERTS=1 UV_NATIVE_TLS=1 .venv/bin/python -m uv pip install --quiet \
       --python .venv/bin/python -e '.[test,plot,record]'; then
    :
  else
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet -e '.[test,plot,record]'
  fi
  echo "$want" > "$stamp"
fi
# The guard's (the G-code lexer's, the setpoint peaks') numba kernels compile on first use
# and are cached next to their modules: compile them here once, so that no
# node or test pays for it (a few tenths of a second when the cache is already there).
.venv/bin/python -c "
from pkm_control.machine import preset_machine
from pkm_control.planning import Guard, GuardConfig
Guard(preset_machine('orthoglide'), GuardConfig()).warm_up()
from pkm_control.program import interpret
interpret('G1 X1 F1\n')  # the G-code lexer's kernel
from pkm_control.runtime import kernels
kernels.warm_up()  # the trajectory node's setpoint peaks
"
