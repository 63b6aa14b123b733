#!/usr/bin/env bash
# The README's test command: set up (the locked package set), lint, run the whole suite on all cores.
#   bash scripts/test.sh [PYTEST ARGS]        -> .venv from requirements.lock
#   bash scripts/test.sh --latest [ARGS]      -> a throw-away environment with the newest releases
#                                                pyproject.toml allows, to find upstream breakage first
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = "--latest" ]; then
  shift
  export PSTO_UNLOCKED=1 PSTO_VENV="${PSTO_VENV:-$(mktemp -d)/venv}"
  echo "[test] --latest: unlocked environment in $PSTO_VENV (removed afterwards)"
  trap 'rm -rf "$(dirname "$PSTO_VENV")"' EXIT
fi
bash scripts/setup.sh
. "${PSTO_VENV:-.venv}/bin/activate"
ruff check .
ruff format --check .
set +e
python -m pytest -n "${PYTEST_WORKERS:-auto}" --dist loadgroup --durations=15 "$@"
status=$?
set -e
if [ "$status" = 5 ]; then  # pytest: no tests collected
  echo "no tests were collected" >&2
  exit 1
fi
exit "$status"
