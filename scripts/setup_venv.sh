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
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -e '.[test,plot,record]'
  echo "$want" > "$stamp"
fi
