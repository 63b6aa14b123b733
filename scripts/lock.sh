#!/usr/bin/env bash
# Regenerate requirements.lock, the exact package set the tests pass with, from pyproject.toml
# (its extras dev and ray included: the suite runs the Ray backend).
#   bash scripts/lock.sh            -> requirements.lock (commit it with the change that needs it)
# The torch pin is the CPU wheel (scripts/torch-cpu.txt); uv finds it where pip's
# find-links points (PIP_FIND_LINKS), or in PyTorch's CPU wheel index.
set -euo pipefail
cd "$(dirname "$0")/.."
UV_VERSION=0.13.15
if ! command -v uv >/dev/null || [ "$(uv --version | cut -d' ' -f2)" != "$UV_VERSION" ]; then
  tools=$(mktemp -d)
  python3 -m venv "$tools/venv"
  "$tools/venv/bin/pip" install -q "uv==$UV_VERSION"
  PATH="$tools/venv/bin:$PATH"
fi
links=()
for dir in ${PIP_FIND_LINKS:-}; do links+=(--find-links "$dir"); done
uv pip compile pyproject.toml --extra dev --extra ray --python-version 3.11 "${links[@]}" \
  --constraints scripts/torch-cpu.txt --no-emit-find-links \
  --custom-compile-command "bash scripts/lock.sh" -o requirements.lock
echo "[lock] requirements.lock: $(grep -c '==' requirements.lock) packages"
