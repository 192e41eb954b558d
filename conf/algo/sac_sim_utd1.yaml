# algo=sac_sim with one SAC update per env step (8 per round of 8 env steps): the lever
# table's first-stage winner on ManiSkill pick-and-place (benchmarks/bench_sim_levers.py,
# 12 CPU-minutes per variant: eval grasped >= 0.8 after 284 CPU-s vs sac_sim's 664), and
# on the unseen test objects ManiSkill's dense reward then got past grasp-and-hold (eval
# success 0.31 at 300k env steps and 0.12 at 400k, placed 0.69, where sac_sim held the
# object without placing it through 400k; DrS's frozen reward did not gain: one seed,
# recipes/results/pick_place/results.md). ~2x fewer env steps per CPU-second than sac_sim.
# sac_sim stays as it was: the published pick-and-place and PickCube runs use it.
defaults:
  - sac_sim
  - _self_
utd: 1.0                 # 8 updates per round of 8 env steps
