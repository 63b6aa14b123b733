#!/usr/bin/env bash
# One-time (idempotent) set-up: system libraries, a virtual environment, the package.
#   bash scripts/setup.sh                    -> .venv with the locked, tested package set
#   PSTO_UNLOCKED=1 bash scripts/setup.sh    -> the newest releases pyproject.toml allows instead
#   PSTO_VENV=DIR bash scripts/setup.sh      -> the environment in DIR instead of .venv
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${PSTO_VENV:-.venv}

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
if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV with $($PY --version)"
  $PY -m venv "$VENV"
fi
. "$VENV/bin/activate"
python -m pip install -q --upgrade pip
if [ "${PSTO_UNLOCKED:-0}" = 1 ]; then
  echo "[setup] PSTO_UNLOCKED=1: newest releases within pyproject.toml's ranges (not the tested set)"
  # Everything upgraded but torch, held at its CPU build (scripts/torch-cpu.txt).
  python -m pip install -q --upgrade --upgrade-strategy eager -c scripts/torch-cpu.txt -e ".[dev,ray]"
else
  # requirements.lock pins every package the tests passed with (torch's CPU wheel included);
  # regenerate it with scripts/lock.sh.
  if ! python -m pip install -q -r requirements.lock; then
    # pip's own error is printed above it: a full disk or a lost network fails here too.
    echo "[setup] could not install requirements.lock (pip's error is above)." >&2
    echo "[setup] If pip found no torch==2.13.0+cpu, that is PyTorch's CPU wheel: point pip at it" >&2
    echo "[setup] (PIP_FIND_LINKS=DIR, or --extra-index-url of PyTorch's CPU index)" >&2
    exit 1
  fi
  python -m pip install -q --no-deps -e .
fi
echo "[setup] ready: $(python -c 'import psto_mj, mujoco, torch, rsl_rl, importlib.metadata as m; print("psto_mj", psto_mj.__version__, "| mujoco", mujoco.__version__, "| torch", torch.__version__, "| rsl-rl-lib", m.version("rsl-rl-lib"))')"
