# DQN for the navigation domain (the setup of the prototype in docs/findings.md §1):
# 13-256-256-5 MLP, Adam 1e-3, batch 256, soft target tau 0.005, gamma 0.99,
# epsilon 1 -> 0.05 over the first 30% of the budget, one update per env step
# of 16 envs, squared TD error (Huber stalled with the DrS offset).
defaults:
  - _off_policy
  - _self_
name: dqn
agent:
  _target_: torchrl_drs.agents.DQNAgent
  hidden: 256
  depth: 2
  gamma: 0.99
  tau: 0.005
  lr: 1.0e-3
  eps_init: 1.0
  eps_end: 0.05
  eps_steps: null        # env steps of the epsilon decay; null: eps_fraction * total_steps
  loss_function: l2
eps_fraction: 0.3        # the decay's share of total_steps when agent.eps_steps is null
collector:
  num_envs: 16
  train_every: 16
  learning_starts: 1000
replay:
  batch_size: 256
utd: 0.0625              # 1 update per round
