# SAC, docs/method.md §6 (paper tables 1-2 and the reference defaults).
defaults:
  - _off_policy
  - _self_
name: sac
agent:
  _target_: torchrl_drs.agents.SACAgent
  hidden: 256
  depth: 3
  gamma: 0.8
  tau: 0.005
  lr: 3.0e-4
  log_std_min: -5.0
  log_std_max: 2.0
  autocast: null         # 'bf16': losses' forward under bfloat16 autocast (CPU speed lever)
collector:
  num_envs: 16
  train_every: 64
  learning_starts: 4000
replay:
  batch_size: 1024
utd: 0.5                 # 32 updates per round
sized_for: gpu           # the paper's configuration: GPU work
