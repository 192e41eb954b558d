# What every algo config holds; algo/sac.yaml and algo/dqn.yaml start from it (defaults list).
# The trainer builds algo.agent with hydra.utils.instantiate, adding the env's
# observation_dim and action_spec and the run's device (null entries: the class defaults).
name: ???
agent:
  _target_: ???          # a torchrl_drs.agents class (the torchrl_drs.agents.Agent protocol)
collector:
  num_envs: ???          # batched training envs
  train_every: ???       # env steps (all envs) per training round: a multiple of num_envs
  learning_starts: ???   # env steps of random actions before the first update
replay:
  buffer_size: null      # rows; null = total_steps (unbounded)
  batch_size: ???        # transitions per agent update
demo_ratio: 0.0          # share of each batch drawn from the demos (RLPD-style; not DrS: off)
utd: ???                 # agent updates per env step: train_every * utd per round
sized_for: cpu           # cpu | gpu: the hardware this configuration is sized for (a note at start if not)
