# What every ManiSkill task config reads from its task family (declared once, in
# torchrl_drs/envs/maniskill/tasks/<family>.py; ${family:<field>} reads it).
env:
  _target_: torchrl_drs.envs.ManiSkillEnv
  env_id: ${family:env_id}
  control_mode: ${family:control_mode}
  max_episode_steps: ${family:horizon}
horizon: ${.env.max_episode_steps}
indicators: ${family:indicators}    # stage name -> env info key, in stage order
success_key: ${family:success_key}
