# drs-compare: learn a reward on a task family's training task, then reuse it and
# baseline rewards on its test task with fresh agents; one table and the curves.
# Always a sweep (Hydra multirun): one job per (reward, seed); the launcher decides
# where the jobs run (joblib: local processes; submitit_local / submitit_slurm).
#   drs-compare experiment=navigation
#   drs-compare experiment=point_pick_place rewards=drs,one_stage,stage_offset seed=0,1
#   drs-compare ... hydra/launcher=submitit_slurm hydra.launcher.partition=gpu
defaults:
  - _self_
  - experiment: point_pick_place   # conf/experiment/: a family's settings (they win over these)
  - override hydra/launcher: joblib
  - override hydra/help: compare

family: ???            # a task family (torchrl_drs/envs/family.py), set by the experiment
tasks:                 # the task configs (conf/task/) of each variant
  train: ${family}_train
  test: ${family}_test
rewards: drs           # this job's reward (a conf/reward name); the sweep lists several
                       # (not `reward`: that is the config group of drs-learn / drs-reuse)
seed: 0
variants: [test]       # reuse on these variants (keys of `tasks`); [test, train] for both
agent: ???             # the algo of every run (conf/algo: sac_cpu, dqn, sac), fixed before comparing
learn:
  steps: ???           # env steps of the learning phase (learned rewards only)
  overrides: []        # extra drs-learn overrides (Hydra syntax)
reuse:
  steps: ???           # env steps of each reuse run
  overrides: []        # extra drs-reuse overrides
overrides: []          # extra overrides of both phases, e.g. [device=cuda]
demos:
  count: 0             # scripted demos for the learning phase (the family's demonstrator)
  path: null           # or an existing demo file (drs-demos ...)
eval:
  every: ???           # env steps between greedy evaluations
  episodes: ???        # episodes per evaluation (side by side)
log_every: ???
checkpoints: 4         # checkpoints per run (what a kill or a requeue can lose)
resume: true           # continue what a job's folder holds (requeue, or a rerun with its hydra.sweep.dir)
thresholds: [0.5, 0.8] # the table's "steps to" columns
effect_margin: 0.1     # a seed shows the effect when learned - baseline final success >= this
pictures: true         # draw the learned rewards (inspection; the navigation reward map)
inspect_episodes: 16   # random-policy episodes of the reward pictures
publish: null          # also copy the report into this folder (recipes/results/<family>)

hydra:
  mode: MULTIRUN
  sweeper:
    params:            # the sweep: override on the command line, e.g. rewards=drs,sparse seed=0
      seed: 0,1,2      # seed-major: a stopped sweep has whole seeds done first
      rewards: drs,stage_offset,sparse
  sweep:
    dir: outputs/compare/${family}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${rewards}-seed${seed}
  callbacks:
    report:
      _target_: torchrl_drs.comparison_report.CompareReport
  job:
    name: drs-compare
    env_set:
      OMP_NUM_THREADS: "1"
