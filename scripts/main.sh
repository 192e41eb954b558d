#!/usr/bin/env bash
# The README's main command: set up (idempotently), then run the main job: the
# comparison runner (drs-compare) on the point pick-and-place family on the CPU:
# 3-stage DrS reward learning on the train variant (100 scripted demos, 600k env steps),
# then fresh SAC agents for 400k env steps on the unseen test variant with the learned
# reward, the stage-offset control (the DrS formula without its discriminator) and the
# sparse reward, seeds 3 and 4 (conf/experiment/main.yaml); prints the table and writes
# results.md, curves_test.png and the reward pictures into
# outputs/compare/point_pick_place/<time>/. Sized for about 21 min on 2 idle cores.
# Extra arguments are drs-compare (Hydra) overrides, e.g. a short look:
#   bash scripts/main.sh seed=0 learn.steps=100000 reuse.steps=50000
# or another family: bash scripts/main.sh experiment=navigation (see README).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
exec .venv/bin/drs-compare experiment=main "$@"
