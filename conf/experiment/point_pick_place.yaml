# @package _global_
# Point pick-and-place (torchrl_drs/envs/toy/point_pick_place.py), 3-stage DrS with SAC on
# a CPU: learn on the train variant with 100 scripted demos, reuse on the test variant
# (grasp radius 0.06 -> 0.04, mass 1.0 -> 1.5, inertia 0 -> 0.3). The published budget
# (recipes/results/point_pick_place/); scripts/main.sh runs a shorter one.
family: point_pick_place
agent: sac_cpu
learn:
  steps: 600000
  overrides: [reward.disc.batch_size=256]
reuse:
  steps: 500000
demos:
  count: 100
eval:
  every: 50000
  episodes: 64
log_every: 25000
hydra:
  sweeper:
    params:
      rewards: drs,stage_offset,sparse,semi_sparse,dense
