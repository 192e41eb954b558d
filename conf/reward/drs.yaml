# The learned DrS reward: (3k + tanh D_k(s')) / (3K) - 2.
# learn phase: heads trained from the stage buffers; reuse phase: reward.checkpoint=PATH.
name: drs
formulation: drs
env_reward_mode: sparse
one_stage: false
checkpoint: null
disc:
  hidden: 32
  lr: 3.0e-4
  batch_size: 1024       # success and failure states per head per step
  threshold: 0.95        # disc_th: head early stop
  min_episodes: 20       # fewest episodes a logging window needs to judge it
  capacity: null         # rows per stage buffer (null: 2M, allocated lazily)
