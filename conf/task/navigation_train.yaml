# Navigation (paper appendix G.1), map A (declared in torchrl_drs/envs/toy/navigation.py):
# a one-stage task (success = reach the goal). 17x17 grid, bottom and top rooms joined by
# two gates; obs = agent xy, goal xy, 3x3 wall patch (13 values); 5 actions; time limit
# 100 steps.
defaults:
  - base/toy@_here_
  - _self_
name: navigation_train
family: navigation
env:
  map: A
