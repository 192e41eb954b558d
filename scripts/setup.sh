#!/usr/bin/env bash
# Creates or updates the project's virtual environment (.venv) and the CPU Vulkan
# driver that SAPIEN needs when no GPU driver is present. Idempotent: a second
# run only checks stamps and returns in about a second.
#
#   bash scripts/setup.sh            # called by scripts/main.sh and scripts/test.sh
#
# Environment: PYTHON (interpreter for the venv, default python3),
# TORCHRL_DRS_SKIP_VULKAN=1 (skip the driver), VENV (default .venv).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
say() { echo "[setup] $*"; }

if ! command -v "$PYTHON" >/dev/null 2>&1; then
  say "no '$PYTHON' found. Install Python 3.10+ (Debian 12: apt-get install python3 python3-venv)."
  exit 1
fi
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 10))'; then
  say "Python 3.10+ is required, '$PYTHON' is $("$PYTHON" -V 2>&1)."
  exit 1
fi

if [ ! -x "$VENV/bin/python" ]; then
  if ! "$PYTHON" -c 'import ensurepip, venv' >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
      say "installing python3-venv (Debian splits venv out of python3)"
      DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends python3-venv >/dev/null \
        || { apt-get update >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends python3-venv >/dev/null; }
    else
      say "Python's venv module is missing. Run: sudo apt-get install python3-venv"
      exit 1
    fi
  fi
  say "creating $VENV"
  "$PYTHON" -m venv "$VENV"
fi

# Reinstall only when the dependency declaration changed.
stamp="$VENV/.torchrl_drs.stamp"
want=$(cat pyproject.toml setup.cfg | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  say "installing torchrl-drs and its pinned dependencies into $VENV (first time: a few minutes)"
  "$VENV/bin/python" -m pip install --quiet --upgrade pip
  "$VENV/bin/python" -m pip install --quiet -e ".[dev]"
  echo "$want" > "$stamp"
else
  say "$VENV is up to date"
fi

bash scripts/install_vulkan.sh "$VENV/bin/python"
