#!/usr/bin/env bash
# The README's test command: set up, lint, run the whole test suite on all cores.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
ruff check .
ruff format --check .
set +e
python -m pytest -n "${PYTEST_WORKERS:-auto}" --durations=15 "$@"
status=$?
set -e
if [ "$status" = 5 ]; then  # pytest: no tests collected
  echo "no tests were collected" >&2
  exit 1
fi
exit "$status"
