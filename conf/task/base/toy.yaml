# What every pure-torch task config reads from its task family (declared once, in
# torchrl_drs/envs/toy/<family>.py; ${family:<field>} reads it).
env:
  _target_: ${family:env_target}
  max_steps: ${family:horizon}
horizon: ${.env.max_steps}
indicators: ${family:indicators}    # stage name -> env info key, in stage order
success_key: ${family:success_key}
