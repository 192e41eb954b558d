# Turn-faucet family (DRS_SPEC §7), TEST faucets (never seen while learning the reward): ManiSkill's TurnFaucet task
# (torchrl_drs.envs.turn_faucet.TurnFaucetSetEnv) on a chosen faucet set; a 2-stage task:
# handle moving (target joint velocity > 0.01 rad/s), success (angle beyond 90% of range).
# Panda, pd_ee_delta_pose, horizon 100, state obs (+ handle centre, finger centres,
# handle speed). task.env.faucets=generated (default, offline: 10 designs here, 50 in
# turn_faucet_test) | partnet (downloaded PartNet-Mobility: the reference's 10 ids / the other 50).
name: turn_faucet_test
family: turn_faucet
env:
  _target_: torchrl_drs.envs.ManiSkillEnv
  env_id: TurnFaucetSet-v1
  control_mode: pd_ee_delta_pose
  max_episode_steps: 100     # the reference horizon
  faucets: generated
  split: test
  reconfiguration_freq: 4    # a new faucet every 4 episodes per CPU env (rebuilding costs ~0.5 s)
horizon: ${.env.max_episode_steps}
indicators:                  # stage order; each is an info key of the env
  moving: handle_moving
success_key: success
