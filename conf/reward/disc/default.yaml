# The stage discriminator of a learned reward and its training (reward.disc).
hidden: 32
lr: 3.0e-4
batch_size: 1024       # success and failure states per head per step
every: 1               # agent updates per discriminator step (the reference's --disc-frequency; 1 = paper)
threshold: 0.95        # disc_th: head early stop
min_episodes: 20       # fewest episodes a logging window needs to judge it
capacity: null         # rows per stage buffer (null: total_steps + demo_rows, at most 2M)
demo_rows: 200000      # room for demo rows in the top buffer when capacity is null
