# ManiSkill3 PickCube-v1 as a 3-stage task: grasped, placed, success.
name: pick_cube
family: pick_place
env:
  _target_: torchrl_drs.envs.ManiSkillEnv
  env_id: PickCube-v1
  control_mode: pd_ee_delta_pos
  max_episode_steps: 100     # the reference horizon
horizon: ${.env.max_episode_steps}
indicators:                  # stage order; each is an info key of the env
  grasped: is_grasped
  placed: is_obj_placed
success_key: success
