# Open-cabinet-door family (docs/method.md §7), TRAINING cabinets; declared once in
# torchrl_drs/envs/maniskill/tasks/open_cabinet_door.py. ManiSkill's OpenCabinetDoor
# task on a chosen cabinet set: handle grasped (both fingers press on the handle), door
# open enough (beyond 90% of its range), success (open enough and the door static).
# Fetch, pd_joint_vel (13-d: 7 arm joint velocities, gripper, head/torso deltas, base
# forward/turn velocities), horizon 100, state obs (+ fingers, joint axis, door pose and
# velocities, remaining angle, handle orientation, finger-to-handle distances).
# task.env.cabinets=generated (default, offline: 2 cabinets = 4 doors here, 3 = 6 doors
# in open_cabinet_door_test) | partnet (downloaded PartNet-Mobility: the reference's
# 1000, 1065 / 1034, 1052, 1078).
defaults:
  - base/maniskill@_here_
  - _self_
name: open_cabinet_door_train
family: open_cabinet_door
env:
  cabinets: generated
  split: train
  # CPU: a new cabinet and door every 4 episodes per env (rebuilding a scene costs ~0.5 s);
  # GPU (device=cuda): 0, partial resets cannot reconfigure; instead every 2000 batch
  # steps (20 episodes) all episodes are truncated and the full reset that follows
  # draws a new cabinet and door for every scene (ManiSkillEnv reconfigure_every)
  reconfiguration_freq: ${by_device:4,0}
  reconfigure_every: ${by_device:0,2000}
