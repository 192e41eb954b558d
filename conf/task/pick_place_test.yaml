# Pick-and-place family (DRS_SPEC §7), TEST objects (never seen while learning the reward): ManiSkill's PickSingleYCB task
# (torchrl_drs.envs.pick_place.PickSingleObjectEnv) on a chosen object set; a 3-stage
# task: grasped (ManiSkill's grasp check), placed (object within 2.5 cm of the goal),
# success (placed and robot static). Panda, pd_ee_delta_pos, horizon 100, state obs.
# The object set is the config group `objects` (objects=generated|ycb|egad; generated
# by default: primitives here, random convex shapes in pick_place_test).
name: pick_place_test
family: pick_place
env:
  _target_: torchrl_drs.envs.ManiSkillEnv
  env_id: PickSingleObject-v1
  control_mode: pd_ee_delta_pos
  max_episode_steps: 100     # the reference horizon
  objects: generated
  split: test
  # A new object every 4 episodes per CPU env: reconfiguring (rebuilding the scene) costs
  # ~0.5 s, a third of a 100-step episode on our CPUs; 1 = a new object every episode.
  reconfiguration_freq: 4
horizon: ${.env.max_episode_steps}
indicators:                  # stage order; each is an info key of the env
  grasped: is_grasped
  placed: is_obj_placed
success_key: success
