# 2D point pick-and-place, train variant (declared in torchrl_drs/envs/toy/point_pick_place.py):
# a 3-stage task (grasped, placed, success). Arena [-1,1]^2; obs = gripper xy,
# gripper->object, object->goal, velocity, closed, grasped (10 values, relative
# vectors, no absolute goal); action = dx, dy, grip (Bounded [-1,1]^3); grasp radius
# 0.06, object mass 1.0 (no slow-down), inertia 0.0; time limit 100 steps.
defaults:
  - base/toy@_here_
  - _self_
name: point_pick_place_train
family: point_pick_place
env:
  variant: train
