#!/usr/bin/env bash
# Set up everything citywalker needs from a clean clone: a virtual environment in .venv with the CPU build of
# torch first (so no later requirement pulls a multi-GB CUDA build), then the package with its test tools.
# Idempotent: a second run only checks. Set CITYWALKER_TORCH to install another torch (e.g. "torch>=2.4").
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
VPY=.venv/bin/python
if ! $VPY -c "import torch" >/dev/null 2>&1; then
  $VPY -m pip install -q --upgrade pip
  $VPY -m pip install -q "${CITYWALKER_TORCH:-torch==2.13.0}"
fi
stamp=.venv/.citywalker-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  $VPY -m pip install -q -e ".[dev]"
  touch "$stamp"
fi
# Browser for the phone-GPS page tests (Debian's chromium; no browser download).
if [ ! -x /usr/bin/chromium ] && command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
    || echo "setup: could not install chromium; browser tests will be skipped" >&2
fi
# ROS 1 (Debian's ros-core and rospy, for the ROS node and its tests against a real roscore).
if [ ! -x /usr/bin/roscore ] && command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq ros-core python3-rospy \
    python3-sensor-msgs python3-geometry-msgs python3-nav-msgs python3-std-msgs >/dev/null) \
    || echo "setup: could not install ROS 1 (ros-core, python3-rospy); the ROS node tests will fail in CI" >&2
fi
