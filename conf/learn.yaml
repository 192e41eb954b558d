# drs-learn: learn a reward on a family's training tasks while SAC trains there.
defaults:
  - base
  - task: pick_cube
  - objects: null       # pick_place family only: objects=generated|generated_sized|ycb|egad
  - algo: sac
  - reward: drs
  - logger: csv
  - override hydra/help: learn
  - _self_

phase: learn
total_steps: 2000000

hydra:
  run:
    dir: outputs/learn/${task.name}/${reward.name}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/learn/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${task.name}-${reward.name}-seed${seed}
