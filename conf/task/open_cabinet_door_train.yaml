# Open-cabinet-door family (DRS_SPEC §7), TRAINING cabinets: ManiSkill's OpenCabinetDoor
# task (torchrl_drs.envs.open_cabinet_door.OpenCabinetDoorSetEnv) on a chosen cabinet set;
# a 3-stage task: handle grasped (both fingers press on the handle), door open enough
# (beyond 90% of its range), success (open enough and the door static).
# Fetch, pd_joint_vel (13-d: 7 arm joint velocities, gripper, head/torso deltas, base
# forward/turn velocities), horizon 100, state obs (+ fingers, joint axis, door pose and
# velocities, remaining angle, handle orientation, finger-to-handle distances).
# task.env.cabinets=generated (default, offline: 2 cabinets = 4 doors here, 3 = 6 doors in open_cabinet_door_test) | partnet (downloaded PartNet-Mobility:
# the reference's 1000, 1065 / 1034, 1052, 1078).
name: open_cabinet_door_train
family: open_cabinet_door
env:
  _target_: torchrl_drs.envs.ManiSkillEnv
  env_id: OpenCabinetDoorSet-v1
  control_mode: pd_joint_vel
  max_episode_steps: 100     # the reference horizon
  cabinets: generated
  split: train
  reconfiguration_freq: 4    # a new cabinet and door every 4 episodes per CPU env
horizon: ${.env.max_episode_steps}
indicators:                  # stage order; each is an info key of the env
  grasped: handle_grasped
  open: open_enough
success_key: success
