# DQN for the navigation domain (the setup of FINDINGS.md's prototype):
# 13-256-256-5 MLP, Adam 1e-3, batch 256, soft target tau 0.005, gamma 0.99,
# epsilon 1 -> 0.05 over the first 30% of the budget, one update per env step
# of 16 envs, squared TD error (Huber stalled with the DrS offset).
name: dqn
num_envs: 16
hidden: 256
depth: 2
gamma: 0.99
tau: 0.005
lr: 1.0e-3
batch_size: 256
train_every: 16          # env steps (all envs) per training round
utd: 0.0625              # 1 update per round
learning_starts: 1000
buffer_size: null        # null = total_steps
eps_init: 1.0
eps_end: 0.05
eps_fraction: 0.3        # decay over this fraction of total_steps (eps_steps overrides)
eps_steps: null
loss_function: l2
