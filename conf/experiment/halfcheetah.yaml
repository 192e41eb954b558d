# @package _global_
# HalfCheetah damping transfer (paper appendix G.2, docs/halfcheetah.md): one-stage DrS,
# success = episode return > 4800; learn on the standard cheetah, reuse on the one whose
# front-leg joints have 1.5x damping; DrS against the env's own (human) reward and sparse.
# DrS learning needs success demos from an agent that already runs past 4800 (the paper's
# came from RL agents): drs-demos halfcheetah --agent <a reward=dense run>, then
#   drs-compare experiment=halfcheetah demos.path=<those demos> seed=0,1,2
# The report adds each run's final human return (eval/env_return) to the success table.
# SAC as in docs/halfcheetah.md's 250k-step human-reward run (gamma 0.99: the shipped
# SAC configs keep the paper's 0.8, tuned for its short manipulation horizons). A
# GPU-sized budget: on these CPUs 1M env steps at this UTD take several hours.
family: halfcheetah
agent: sac_cpu
learn:
  steps: 1000000
  overrides: [reward.disc.batch_size=256]
reuse:
  steps: 1000000
overrides:
  - algo.agent.gamma=0.99
  - algo.agent.hidden=256
  - algo.agent.depth=2
  - algo.collector.num_envs=16
  - algo.collector.train_every=64
  - algo.collector.learning_starts=5000
  - algo.utd=0.25
demos:
  path: null
eval:
  every: 50000
  episodes: 8
log_every: 10000
thresholds: [0.5, 0.8]
hydra:
  sweeper:
    params:
      rewards: drs,dense,sparse
