# drs-reuse: train a fresh agent on a test task with a frozen learned reward
# (reward=drs reward.checkpoint=PATH) or a baseline reward.
defaults:
  - base
  - task: pick_cube
  - objects: null       # pick_place family only: objects=generated|generated_sized|ycb|egad
  - algo: sac
  - reward: drs
  - logger: csv
  - override hydra/help: reuse
  - _self_

phase: reuse
total_steps: 6000000
algo:
  agent:
    tau: 0.01          # the reference reuse script's default

hydra:
  run:
    dir: outputs/reuse/${task.name}/${reward.name}/seed${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/reuse/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${task.name}-${reward.name}-seed${seed}
