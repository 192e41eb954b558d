# HalfCheetah (paper appendix G.2; declared in torchrl_drs/envs/locomotion/halfcheetah.py):
# Gymnasium's MuJoCo HalfCheetah-v5 (the paper used v3), one stage: success = episode
# return (the env's own reward) > 4800, known at the episode's end (1000 steps). Obs =
# qpos without x (8) + qvel (9); action = 6 joint torques in [-1, 1]. Standard model.
# The env's own (human) reward is reward=dense. Budgets and commands: docs/halfcheetah.md.
defaults:
  - base/toy@_here_     # what every in-process (non-ManiSkill) task reads from its family
  - _self_
name: halfcheetah_train
family: halfcheetah
env:
  variant: train
