# Shared by conf/learn.yaml and conf/reuse.yaml (the two phases differ by config only).
seed: 0
device: cpu            # cpu | cuda: torch and the ManiSkill simulation (unless task.env.sim_backend says otherwise)
threads: 1             # torch / OMP threads (docs/platform.md: 1 is fastest under load on 2 cores)
total_steps: ???       # env steps, all envs together
log_every: 10000       # env steps per logging window (head early stop is judged per window)
progress: true         # tqdm bar
resume: false          # true: continue from <run dir>/checkpoints (same hydra.run.dir)
demos: null            # learning phase: success demos for the top stage buffer
eval:
  every: 100000        # env steps; 0 disables periodic evaluation
  episodes: 10
  num_envs: 2          # eval envs run side by side
checkpoint:
  every: 50000         # env steps between checkpoints (what a kill can lose at most)
  keep_last: 2
