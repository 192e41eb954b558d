# 2D point pick-and-place, train variant: a 3-stage task (grasped, placed, success).
# Arena [-1,1]^2; obs = gripper xy, gripper->object, object->goal, velocity, closed,
# grasped (10 values, relative vectors, no absolute goal); action = dx, dy, grip (Bounded [-1,1]^3);
# grasp radius 0.06, object mass 1.0 (no slow-down), inertia 0.0; time limit 100 steps.
name: point_pick_place_train
family: point_pick_place
env:
  _target_: torchrl_drs.envs.point_pick_place.PointPickPlaceEnv
  variant: train
  max_steps: 100
horizon: ${.env.max_steps}
indicators:                  # stage order; each is an info key of the env
  grasped: is_grasped
  placed: is_placed
success_key: success
