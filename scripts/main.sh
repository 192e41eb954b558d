#!/usr/bin/env bash
# The README's main command: set up (idempotently), then run the main job.
# Until the Hydra recipes land this is the quickstart: real ManiSkill3 PickCube-v1
# on the CPU, stage indicators -> stage buffers -> discriminator training -> a saved,
# re-loaded and checked reward artifact. Extra arguments go to the job (--help).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
exec .venv/bin/python recipes/quickstart.py "$@"
