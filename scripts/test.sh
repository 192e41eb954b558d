#!/usr/bin/env bash
# The README's test command: set up (idempotently), then run the default test suite.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -m slow` or `-k buffers`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
exec .venv/bin/python -m pytest -m "not slow" "$@"
