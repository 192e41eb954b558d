# 2D point pick-and-place, test variant (never seen while learning): a 3-stage task
# (grasped, placed, success). Same arena, start ranges and obs layout as the train variant
# (10 values); only the physics differ: grasp radius 0.04, object mass 1.5 (carrying at
# 2/3 speed), inertia 0.3 (momentum: the gripper must brake); time limit 100 steps.
name: point_pick_place_test
family: point_pick_place
env:
  _target_: torchrl_drs.envs.point_pick_place.PointPickPlaceEnv
  variant: test
  max_steps: 100
horizon: ${.env.max_steps}
indicators:                  # stage order; each is an info key of the env
  grasped: is_grasped
  placed: is_placed
success_key: success
