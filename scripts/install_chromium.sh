#!/usr/bin/env bash
# Debian's headless Chromium for the report.html browser test (tests/test_report_html.py), when absent.
set -euo pipefail
command -v chromium >/dev/null && exit 0
SUDO=$([ "$(id -u)" = 0 ] && echo "" || echo sudo)
$SUDO apt-get update -qq && $SUDO apt-get install -y -qq chromium
