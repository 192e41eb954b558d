# drs-reuse --help
app_name: drs-reuse
header: |
  drs-reuse: train a fresh agent on a task family's (unseen) TEST tasks with a frozen
  learned reward (reward=drs reward.checkpoint=<reward.pt from drs-learn>) or a baseline.

  DrS (Dense reward learning from Stages) runs in two phases with one training loop:
    1. drs-learn  (phase=learn): learn the reward on the training tasks -> reward.pt.
    2. drs-reuse  (phase=reuse): reuse it, frozen; the artifact is checked against the env
       (observation size, stages, indicator names) before any training.
footer: |
  Examples:
    drs-reuse task=point_pick_place_test algo=sac_cpu reward=drs reward.checkpoint=/abs/path/reward.pt
    drs-reuse task=pick_place_test algo=sac_cpu reward=dense total_steps=1000000
    drs-reuse -m seed=0,1,2 reward=drs,sparse,stage_offset reward.checkpoint=/abs/path/reward.pt

  Results: outputs/reuse/<task>/<reward>/seed<seed>/<time>/ (config.yaml, metrics.csv,
  checkpoints/); sweeps under multirun/. A killed run continues with the same
  hydra.run.dir and resume=true. Show the composed config with --cfg job.
template: |
  ${hydra.help.header}
  Config groups (pick one with group=option):
    task     the task family and split (env, stage indicators, horizon)
    algo     the agent: sac (the paper's, GPU-sized), sac_cpu (CPU-sized, pure-torch tasks),
             sac_sim / sac_sim_utd1 (CPU-sized for a simulator-bound env: ManiSkill), dqn
    reward   drs, sum_tanh, one_stage, gail_stages (learned); dense, sparse, sparse_stages,
             semi_sparse, stage_offset
    objects  pick_place object set: generated (offline), generated_sized (offline; test
             shapes at the training sizes), ycb, egad
    logger   csv (always written), wandb, tensorboard

  $APP_CONFIG_GROUPS
  ${hydra.help.footer}
