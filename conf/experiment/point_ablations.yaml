# @package _global_
# The appendix E ablations on point pick-and-place (docs/method.md §9.1): DrS against
# GAIL with stage indicators (reward=gail_stages) and DrS without stage indicators
# (one_stage), each learned on the train variant and reused frozen on the test variant,
# beside the sparse and semi-sparse rewards. The point experiment's budget and settings.
#   drs-compare experiment=point_ablations
defaults:
  - point_pick_place
  - _self_
hydra:
  sweeper:
    params:
      rewards: drs,gail_stages,one_stage,sparse,semi_sparse
