# @package _global_
# Navigation (paper appendix G.1): one-stage DrS with DQN, learn on map A (no demos: the
# agent's own successes fill the stage buffer), reuse on map B (gates moved).
family: navigation
agent: dqn
learn:
  steps: 300000
reuse:
  steps: 200000
eval:
  every: 20000
  episodes: 500
log_every: 20000
checkpoints: 1
thresholds: [0.5, 0.9]
