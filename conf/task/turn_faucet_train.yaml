# Turn-faucet family (docs/method.md §7), TRAINING faucets; declared once in
# torchrl_drs/envs/maniskill/tasks/turn_faucet.py. ManiSkill's TurnFaucet task on a
# chosen faucet set: handle moving (target joint velocity > 0.01 rad/s), success
# (angle beyond 90% of range); Panda, pd_ee_delta_pose, horizon 100, state obs (+ handle
# centre, finger centres, handle speed). task.env.faucets=generated (default, offline:
# 10 designs here, 50 in turn_faucet_test) | partnet (downloaded PartNet-Mobility: the
# reference's 10 ids / the other 50).
defaults:
  - base/maniskill@_here_
  - _self_
name: turn_faucet_train
family: turn_faucet
env:
  faucets: generated
  split: train
  # CPU: a new faucet every 4 episodes per env (rebuilding a scene costs ~0.5 s);
  # GPU (device=cuda): 0, partial resets cannot reconfigure; instead every 2000 batch
  # steps (20 episodes) all episodes are truncated and the full reset that follows
  # draws a new faucet for every scene (ManiSkillEnv reconfigure_every)
  reconfiguration_freq: ${by_device:4,0}
  reconfigure_every: ${by_device:0,2000}
