#!/usr/bin/env bash
# The README's main command: set up (idempotently), then run the main job: the
# navigation experiment (paper appendix G.1) on the CPU: one-stage DrS reward
# learning on map A, reuse on map B against the sparse reward and the stage-offset
# control, 3 seeds each; prints the table and writes curves.png / reward_map.png.
# 12-30 min on 2 cores at the default budget. Extra arguments go to the job
# (drs-compare overrides; e.g. `seed=0 learn.steps=100000 reuse.steps=100000` for a short look).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
exec .venv/bin/drs-compare experiment=navigation "$@"
