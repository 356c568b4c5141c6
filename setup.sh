#!/usr/bin/env bash
# Set up doremi_bt on a fresh machine: Graphviz (for SVG/PNG tree dumps) and a virtual environment.
set -euo pipefail
cd "$(dirname "$0")"

if ! command -v dot >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    (apt-get update -qq && apt-get install -y -qq graphviz >/dev/null) \
      || echo "setup: could not install graphviz; tree dumps will be .txt and .dot only" >&2
  else
    echo "setup: graphviz not found (sudo apt-get install graphviz); tree dumps will be .txt and .dot only" >&2
  fi
fi

PYTHON=${PYTHON:-python3.11}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# Pinned first: a looser torch requirement pulls a multi-GB CUDA build.
.venv/bin/python -m pip install -q torch==2.13.0
.venv/bin/python -m pip install -q -e '.[dev]'
