#!/usr/bin/env bash
# Idempotent set-up on a fresh Debian machine: system library for Open3D, a virtual environment
# in .venv with the CPU build of torch (unless one is already installed), and i2pbench itself.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq && $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null
fi

[ -x .venv/bin/python ] || python3 -m venv .venv
PIP=".venv/bin/python -m pip"
if ! .venv/bin/python -c "import torch" 2>/dev/null; then
    $PIP install -q torch==2.13.0
fi
stamp=.venv/.i2pbench-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    $PIP install -q -e ".[dev]"
    touch "$stamp"
fi
