# drs-compare --help
app_name: drs-compare
header: |
  drs-compare: learn a reward on a task family's training task, then reuse it and
  baseline rewards on its test task with fresh agents; one table, the curves, the
  learned reward's pictures. Always a sweep: one job per (rewards, seed).
footer: |
  Examples:
    drs-compare experiment=main                                   (= bash scripts/main.sh)
    drs-compare experiment=navigation
    drs-compare experiment=point_pick_place variants=[test,train]
    drs-compare experiment=main rewards=drs,stage_offset,sparse,one_stage seed=0,1
    drs-compare experiment=main hydra/launcher=submitit_slurm hydra.launcher.partition=gpu
    drs-compare experiment=main hydra.sweep.dir=<a stopped sweep's folder>   (continues it)

  Keys: rewards (conf/reward names, the sweep), seed, variants, learn.steps, reuse.steps,
  eval.every, eval.episodes, demos.count, learn.overrides / reuse.overrides / overrides
  (drs-learn / drs-reuse overrides), publish (copy the report there), pictures.
  Results: outputs/compare/<family>/<time>/ (results.md, rows.json, curves_<variant>.png;
  one folder per job: learn/, reuse-<variant>/). Show the composed config with --cfg job.
template: |
  ${hydra.help.header}
  Config groups (pick one with group=option):
    experiment   a family's comparison: main, point_pick_place, point_ablations, navigation, halfcheetah

  $APP_CONFIG_GROUPS
  ${hydra.help.footer}
