"""The tiny point pick-and-place learning run several tests start from (real trainer, ~1 s)."""

from __future__ import annotations

#: drs-learn / drs-reuse overrides: 16 envs, 20-step episodes, a few updates per round.
TINY = [
    "task=point_pick_place_train",
    "algo=sac_cpu",
    "algo.collector.num_envs=16",
    "algo.collector.train_every=64",
    "algo.collector.learning_starts=256",
    "algo.replay.batch_size=64",
    "reward.disc.batch_size=64",
    "reward.disc.min_episodes=1",
    "log_every=512",
    "eval.episodes=0",
    "progress=false",
    "task.env.max_steps=20",
]
