# SAC sized for a CPU (the paper configuration, algo=sac, is GPU work): many batched
# envs, one update per 16 env steps, 2x128 networks, batch 256. Measured ~1700-1900
# env steps/s on one thread with PointPickPlaceEnv (learning phase, K=3, with the
# discriminator step) against ~215 for 16 envs at UTD 0.5 with the same networks.
defaults:
  - sac
  - _self_
name: sac
num_envs: 128
hidden: 128
depth: 2
batch_size: 256
train_every: 128         # env steps (all envs) per training round
utd: 0.0625              # 8 updates per round
learning_starts: 4096
