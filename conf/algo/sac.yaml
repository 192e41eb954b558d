# SAC, DRS_SPEC §6 (paper tables 1-2 and the reference defaults).
name: sac
num_envs: 16
hidden: 256
depth: 3
gamma: 0.8
tau: 0.005
lr: 3.0e-4
batch_size: 1024
train_every: 64          # env steps (all envs) per training round
utd: 0.5                 # updates per env step: 32 per round
learning_starts: 4000
buffer_size: null        # null = total_steps (unbounded)
log_std_min: -5.0
log_std_max: 2.0
autocast: null           # 'bf16': losses' forward under bfloat16 autocast (CPU speed lever)
