#!/usr/bin/env bash
# The README's main command: set everything up, then train briefly, evaluate and render.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
python -m psto_mj.demo "$@"
