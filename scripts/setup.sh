#!/usr/bin/env bash
# One-time (idempotent) set-up: system libraries, a virtual environment, the package.
#   bash scripts/setup.sh        -> .venv with psto_mj installed (editable) and its dev tools
set -euo pipefail
cd "$(dirname "$0")/.."

# Headless rendering needs Mesa's OSMesa (EGL through Mesa works too).
if ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "[setup] installing libosmesa6 (headless OpenGL)"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libosmesa6 >/dev/null
  else
    echo "[setup] warning: libOSMesa not found; install libosmesa6 (or set MUJOCO_GL=egl) to render video" >&2
  fi
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv with $($PY --version)"
  $PY -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip
# The CPU build of torch, pinned: an unpinned torch pulls a multi-GB CUDA build.
python -m pip install -q "torch==2.13.0"
python -m pip install -q -e ".[dev]"
echo "[setup] ready: $(python -c 'import psto_mj, mujoco, torch; print("psto_mj", psto_mj.__version__, "| mujoco", mujoco.__version__, "| torch", torch.__version__)')"
