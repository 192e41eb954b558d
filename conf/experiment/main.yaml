# @package _global_
# The README's main job (scripts/main.sh): point pick-and-place at a budget sized for
# about 21 minutes on 2 idle CPU cores: DrS against the stage-offset control and the
# sparse reward on the test variant, 2 seeds. The budget follows the earlier 3-seed
# measurement (seeds 0-2, learn 600k / reuse 500k: DrS starts to succeed on the test
# variant after ~350k reuse steps) and a first attempt at learn 400k / reuse 250k
# (seed 0: no stage reached by any reward); seeds 3 and 4 were used by neither.
defaults:
  - point_pick_place
  - _self_
learn:
  steps: 600000
reuse:
  steps: 400000
eval:
  every: 25000
hydra:
  sweeper:
    params:
      seed: 3,4
      rewards: drs,stage_offset,sparse
