# Navigation (paper appendix G.1), map B (gates moved; never seen while learning): a one-stage task (success = reach the goal).
# 17x17 grid, bottom and top rooms joined by two gates; obs = agent xy, goal xy,
# 3x3 wall patch (13 values); 5 actions; time limit 100 steps.
name: navigation_test
family: navigation
env:
  _target_: torchrl_drs.envs.navigation.NavigationEnv
  map: B
  max_steps: 100
horizon: ${.env.max_steps}
indicators: {}     # one stage: success only
success_key: success
