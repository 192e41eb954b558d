# The env's own human-engineered dense reward (ManiSkill's normalized_dense, in [0, 1]).
name: dense
formulation: null
env_reward_mode: normalized_dense
one_stage: false
checkpoint: null
