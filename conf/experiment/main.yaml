# @package _global_
# The README's main job (scripts/main.sh): point pick-and-place at a budget that fits
# about 20 minutes on 2 CPU cores: DrS against the stage-offset control and the sparse
# reward on the test variant, 3 seeds. Chosen with seed 10 only (seeds 0-2 unused then).
defaults:
  - point_pick_place
  - _self_
learn:
  steps: 400000
reuse:
  steps: 250000
eval:
  every: 25000
hydra:
  sweeper:
    params:
      rewards: drs,stage_offset,sparse
