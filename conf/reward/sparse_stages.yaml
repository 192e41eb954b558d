# The sparse reward (1 at success, else 0) read from the stage index (k = K at success)
# instead of the env: the same values as reward=sparse, but recomputed at sample time,
# so it also works with demo rows in the agent's batches (algo.demo_ratio). ManiSkill's sparse
# reward also gives -1 on info["fail"]; none of this repository's families has one.
name: sparse_stages
formulation: sparse_stages
env_reward_mode: sparse
one_stage: false
checkpoint: null
