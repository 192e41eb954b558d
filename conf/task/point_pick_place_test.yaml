# 2D point pick-and-place, test variant (never seen while learning): same arena, start
# ranges and obs layout as the train variant; only the physics differ: grasp radius
# 0.04, object mass 1.5 (carrying at 2/3 speed), inertia 0.3 (momentum: the gripper
# must brake).
defaults:
  - point_pick_place_train
  - _self_
name: point_pick_place_test
env:
  variant: test
