#!/usr/bin/env bash
# The README's test command: set up (idempotently), then run the default test suite.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -m slow` or `-k buffers`.
# The tests run in parallel (pytest-xdist, one torch thread each): one worker per core,
# at most 4 (a ManiSkill test holds ~1-2 GB); TEST_WORKERS=N sets the count,
# TEST_WORKERS=0 runs them in this process. `--dist loadfile` keeps each test file in
# one worker, so a module's fixtures (a trained run, a generated asset set) are built once.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
# the cores this process may use (GNU nproc would also honour OMP_NUM_THREADS: not wanted here)
cores=$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc 2>/dev/null || echo 1)
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
workers=${TEST_WORKERS:-$((cores < 4 ? cores : 4))}
exec .venv/bin/python -m pytest -m "not slow" -n "$workers" --dist loadfile "$@"
