# Control: the DrS formula without its discriminator term, k / K - 2.
name: stage_offset
formulation: stage_offset
env_reward_mode: sparse
one_stage: false
checkpoint: null
