# SAC sized for a CPU (the paper configuration, algo=sac, is GPU work): many batched
# envs, one update per 16 env steps, 2x128 networks, batch 256. Measured 1564 env
# steps/s per window on one idle thread in the DrS learning phase on PointPickPlaceEnv
# (benchmarks/bench_cpu_levers.py), 0.02x of that for the paper's config (algo=sac).
defaults:
  - sac
  - _self_
name: sac
agent:
  hidden: 128
  depth: 2
collector:
  num_envs: 128
  train_every: 128
  learning_starts: 4096
replay:
  batch_size: 256
utd: 0.0625              # 8 updates per round
sized_for: cpu
