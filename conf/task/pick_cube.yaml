# ManiSkill3 PickCube-v1 as a 3-stage task (grasped, placed, success); declared in
# torchrl_drs/envs/maniskill/tasks/pick_cube.py. One cube, no test split.
defaults:
  - base/maniskill@_here_
  - _self_
name: pick_cube
family: pick_cube
