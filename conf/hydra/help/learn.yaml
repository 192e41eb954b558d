# drs-learn --help
app_name: drs-learn
header: |
  drs-learn: learn a DrS reward on a task family's TRAINING tasks while SAC trains there.

  DrS (Dense reward learning from Stages) runs in two phases with one training loop:
    1. drs-learn  (phase=learn): the agent trains on the family's training tasks; K
       discriminator heads learn, per stage, which next states lead past it; the reward
       (3k + tanh D_k(s')) / (3K) - 2 is written to <run dir>/reward.pt.
    2. drs-reuse  (phase=reuse): the frozen reward trains a fresh agent on unseen test
       tasks (reward=drs reward.checkpoint=<path>), or a baseline reward.
footer: |
  Examples:
    drs-learn task=point_pick_place_train algo=sac_cpu demos=demos.pt total_steps=600000
    drs-learn task=pick_place_train algo=sac demos=demos/pick_place_train.h5 device=cuda
    drs-learn -m seed=0,1,2 task=navigation_train algo=dqn reward=one_stage total_steps=300000

  Results: outputs/learn/<task>/<reward>/seed<seed>/<time>/ (config.yaml, metrics.csv,
  checkpoints/, reward.pt); a killed run continues with the same hydra.run.dir and
  resume=true. Demos: drs-demos <family>. Override any key with key=value; show the
  composed config with --cfg job.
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
