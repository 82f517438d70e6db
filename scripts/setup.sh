#!/usr/bin/env bash
# Idempotent install for a fresh machine: system GL libraries for headless rendering (if missing),
# a virtual environment in .venv, the CPU build of torch, and the project with every extra.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}

need_gl=0
for lib in libEGL.so.1 libOpenGL.so.0 libgbm.so.1; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || need_gl=1
done
if [ "$need_gl" = 1 ] && command -v apt-get >/dev/null 2>&1; then
  echo "setup: installing headless GL libraries (EGL/Mesa)"
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq && $SUDO apt-get install -y -qq libegl1 libegl-mesa0 libopengl0 libgl1-mesa-dri libgbm1 libglvnd0 >/dev/null
fi

[ -x .venv/bin/python ] || "$PY" -m venv .venv
stamp_now=$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -c1-16)
if [ "$(cat .venv/.setup-stamp 2>/dev/null)" != "$stamp_now" ]; then
  echo "setup: installing into .venv (CPU torch first, then the project with all extras)"
  .venv/bin/python -m pip install -q --upgrade pip
  # The CPU build of torch: a bare `torch` would pull a CUDA build of several GB.
  .venv/bin/python -m pip install -q "torch==2.13.0"
  .venv/bin/python -m pip install -q -e ".[all,dev]"
  echo "$stamp_now" > .venv/.setup-stamp
fi
