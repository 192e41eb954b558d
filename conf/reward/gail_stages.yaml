# Ablation baseline (appendix E.2): GAIL with stage indicators. An agent-vs-demo
# discriminator D (torchrl's GAILLoss; demos = the positives, so demos= is required when
# learning) and the reward r = k + weight * -log(1 - D(s')): the semi-sparse stage index
# plus the weighted GAIL reward, in both phases.
# learn phase: D trained for the whole run (no head early stop); reuse: reward.checkpoint=PATH.
defaults:
  - disc: default        # reward.disc: hidden, lr, batch_size, capacity, demo_rows (threshold, min_episodes unused)
  - _self_
name: gail_stages
formulation: gail_stages
env_reward_mode: sparse
one_stage: false
checkpoint: null
allow_formulation_mismatch: false
weight: 0.1              # w; the paper tuned it per task without stating a value (docs/method.md)
