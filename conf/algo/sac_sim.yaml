# SAC for a simulator-bound env on the CPU (the ManiSkill families): few envs, one update
# per 4 env steps, 2x256 networks, batch 256. On ManiSkill an env step costs about what
# a SAC update does (8-10 ms per step of 8 PickSingleObject envs vs 16-26 ms per update),
# so sac_cpu's 1 update per 16 env steps leaves the loop ~95% simulator and learns from
# few updates. Chosen from docs/findings.md §3 (PickCube, dense reward: UTD 0.5 got 2-3x
# further than 1/16 at equal wall-clock; the 450k-step calibration ran this config at
# ~95 env steps/s on one shared core). benchmarks/bench_sim_levers.py measures the
# levers (UTD, width, batch, envs) against wall-clock and env steps. sac_cpu stays the
# config of the pure-torch tasks, where an env step is nearly free.
defaults:
  - sac
  - _self_
name: sac
agent:
  hidden: 256
  depth: 2
collector:
  num_envs: 8
  train_every: 8
  learning_starts: 4000
replay:
  batch_size: 256
utd: 0.25                # 2 updates per round of 8 env steps
sized_for: cpu
