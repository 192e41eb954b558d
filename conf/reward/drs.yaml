# The learned DrS reward: (3k + tanh D_k(s')) / (3K) - 2.
# learn phase: heads trained from the stage buffers; reuse phase: reward.checkpoint=PATH.
defaults:
  - disc: default        # reward.disc (conf/reward/disc/); override e.g. reward.disc.lr=1e-3
  - _self_
name: drs
formulation: drs
env_reward_mode: sparse
one_stage: false
checkpoint: null
allow_formulation_mismatch: false  # reuse: true lets a reward learned as another formulation be reused as this one
