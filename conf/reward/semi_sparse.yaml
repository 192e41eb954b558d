# Semi-sparse: reward = stage index k. Mis-specified at gamma 0.8 with success
# termination (staying placed is worth more than succeeding); kept as the paper's baseline.
name: semi_sparse
formulation: semi_sparse
env_reward_mode: sparse
one_stage: false
checkpoint: null
