# The env's own sparse reward: 1 at success, else 0.
name: sparse
formulation: null
env_reward_mode: sparse
one_stage: false
checkpoint: null
