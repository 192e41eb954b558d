"""Quickstart: the DrS components end to end on real ManiSkill3 PickCube-v1, on a CPU.

What it does, top to bottom:

1. A batched ManiSkill3 ``PickCube-v1`` env (``pd_ee_delta_pos``) with the
   3-stage indicators of the pick-and-place family appended: grasped, placed,
   success.
2. A noisy scripted policy (privileged state: it reads tcp->cube and cube->goal
   from the observation; each env gets its own noise level) so that episodes end
   at every stage: some fail before grasping, some drop the cube, some succeed.
3. A torchrl ``Collector``; every batch goes into ``StageBuffers``, which routes
   finished episodes by their highest stage; ``HeadEarlyStop`` watches the reach
   rates; ``DiscriminatorLoss`` trains the heads on 1024 + 1024 states per head.
4. The learned reward per stage on the collected states (bands strictly ordered,
   exactly -1 at success), a saved reward artifact, re-loaded and checked against
   the env, and the reward recomputed at sample time from a replay buffer.

The parts are the trainer's own, from the same builders (``torchrl_drs.builders``)
and config (``conf/learn.yaml`` with ``reward=drs``; the task is this script's).

Run ``.venv/bin/python recipes/quickstart.py`` (``--help`` lists its options).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_module
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector

from torchrl_drs import stage_reward
from torchrl_drs.builders import (
    make_env,
    make_replay_buffer,
    make_reward,
    make_reward_learning,
    observation_dim,
    save_learned_reward,
    stage_names,
)
from torchrl_drs.envs import get_family

# PickCube-v1 state observation layout (ManiSkill 3.0.1): qpos 9, qvel 9,
# is_grasped 1 (index 18), tcp_pose 7, goal_pos 3, obj_pose 7, tcp_to_obj 3
# (36:39), obj_to_goal 3 (39:42); our two stage indicators follow (42:44).
GRASPED, TCP_TO_OBJ, OBJ_TO_GOAL = 18, slice(36, 39), slice(39, 42)
FAMILY = get_family("pick_cube")  # PickCube-v1: grasped, placed, success
INDICATORS = dict(FAMILY.indicators)


class NoisyPickPolicy(torch.nn.Module):
    """Scripted pick-and-place on privileged state, plus per-env Gaussian action noise."""

    def __init__(self, noise: torch.Tensor, seed: int = 0) -> None:
        super().__init__()
        self.register_buffer("noise", noise)
        self.gen = torch.Generator().manual_seed(seed)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        to_obj, to_goal = obs[..., TCP_TO_OBJ], obs[..., OBJ_TO_GOAL]
        grasped = obs[..., GRASPED] > 0.5
        xy = to_obj[..., :2].norm(dim=-1)
        approach = to_obj.clone()
        approach[..., 2] += torch.where(xy > 0.01, 0.05, 0.0)  # hover until aligned
        move = torch.where(grasped.unsqueeze(-1), to_goal, approach)
        close = grasped | ((xy < 0.01) & (to_obj[..., 2].abs() < 0.01))
        action = torch.cat(
            [(8 * move).clamp(-1, 1), torch.where(close, -1.0, 1.0).unsqueeze(-1)], -1
        )
        noise = torch.randn(action.shape, generator=self.gen) * self.noise.unsqueeze(-1)
        return (action + noise).clamp(-1, 1)


def rates(highest: torch.Tensor, n_stages: int) -> str:
    if highest.numel() == 0:
        return "no finished episode"
    reach = [(highest >= k).float().mean().item() for k in range(1, n_stages + 1)]
    return " ".join(
        f"{name}={r:.2f}" for name, r in zip([*INDICATORS, "success"], reach, strict=True)
    )


def quickstart_config(args: argparse.Namespace) -> DictConfig:
    """``conf/learn.yaml`` with ``task=pick_cube``, a shorter horizon and ``reward=drs`` (10x the paper's disc lr: few steps here)."""
    frames = args.num_envs * args.horizon
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(
            "learn",
            overrides=[
                "task=pick_cube",  # the family's env, indicators and success key
                f"task.env.max_episode_steps={args.horizon}",
                "reward=drs",
                f"reward.disc.lr={3e-4 * 10}",
                "reward.disc.min_episodes=4",
                f"reward.disc.batch_size={args.disc_batch}",
                f"seed={args.seed}",
                f"total_steps={frames * args.batches}",
                f"algo.replay.buffer_size={frames}",
                "algo.replay.batch_size=256",
            ],
        )
    return cfg


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=4)
    parser.add_argument("--batches", type=int, default=8, help="collector batches")
    parser.add_argument("--horizon", type=int, default=50, help="episode time limit (steps)")
    parser.add_argument("--disc-steps", type=int, default=40, help="discriminator steps per batch")
    parser.add_argument("--disc-batch", type=int, default=1024, help="states per head and side")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("outputs/quickstart"))
    args = parser.parse_args(argv)
    cfg = quickstart_config(args)
    device = torch.device("cpu")
    torch.manual_seed(args.seed)
    t_start = time.perf_counter()

    print(
        f"[1/4] ManiSkill3 PickCube-v1 x {args.num_envs} envs (CPU sim), stage indicators {list(INDICATORS)} + success"
    )
    env = make_env(cfg, args.num_envs, seed=args.seed)
    n_stages = len(stage_names(cfg))

    noise = torch.linspace(0.0, 1.5, args.num_envs)
    policy = TensorDictModule(
        NoisyPickPolicy(noise, args.seed), in_keys=["observation"], out_keys=["action"]
    )
    print(
        f"[2/4] noisy scripted policy, action noise std per env: {[round(x, 2) for x in noise.tolist()]}"
    )

    disc = make_reward(cfg, env, device)  # a fresh discriminator (phase=learn)
    learning = make_reward_learning(cfg, disc, device)  # stage buffers, loss, Adam, early stop
    frames = args.num_envs * args.horizon
    collector = Collector(
        env,
        policy,
        frames_per_batch=frames,
        total_frames=frames * args.batches,
        auto_register_policy_transforms=False,
    )
    print(
        f"[3/4] collecting {frames * args.batches} env steps in {args.batches} batches; "
        f"{args.disc_steps} discriminator steps per batch"
    )
    all_highest = []
    last_batch: TensorDictBase | None = None
    t0 = time.perf_counter()
    for i, batch in enumerate(collector):
        highest = learning.route(batch)
        all_highest.append(highest)
        learning.end_window()  # head early stop, judged after every batch here (trainer: per window)
        out = None
        for _ in range(args.disc_steps):
            step = learning.step()
            if step is None:  # no head has data yet (or all are done)
                break
            out = step
        acc = (
            "-"
            if out is None
            else " ".join(
                "skip" if not a else f"{v:.2f}"
                for v, a in zip(
                    out["accuracy_per_head"].tolist(), out["active_heads"].tolist(), strict=True
                )
            )
        )
        print(
            f"  batch {i + 1}: {highest.numel()} episodes ended ({rates(highest, n_stages)}); "
            f"buffers B_0..B_{n_stages} = {learning.buffers.sizes}; head accuracy [{acc}]; done heads {disc.done.tolist()}"
        )
        last_batch = batch
    collector.shutdown()
    env_time = time.perf_counter() - t0
    print(
        f"  {frames * args.batches} env steps + discriminator training in {env_time:.1f} s; "
        f"all episodes: {rates(torch.cat(all_highest), n_stages)}"
    )

    print("[4/4] the learned reward")
    assert last_batch is not None
    obs, stage = last_batch["next", "observation"], last_batch["next", "stage"]
    reward = stage_reward(disc, obs, stage).squeeze(-1)
    print("  stage  states  reward min / mean / max")
    prev_max = None
    for k in range(n_stages + 1):
        r = reward[stage.squeeze(-1) == k]
        if r.numel():
            print(f"  {k:5d}  {r.numel():6d}  {r.min():+.4f} / {r.mean():+.4f} / {r.max():+.4f}")
            if prev_max is not None and not r.min() > prev_max:
                raise RuntimeError("stage bands overlap: this is a bug")
            prev_max = r.max()
    args.out.mkdir(parents=True, exist_ok=True)
    path = save_learned_reward(cfg, disc, args.out / "reward.pt")
    # the reuse phase's reward: loaded from the artifact, checked against the env, frozen
    cfg.phase, cfg.reward.checkpoint = "reuse", str(path)
    disc2 = make_reward(cfg, env, device)
    print(
        f"  saved {path} (K={disc2.n_stages}, obs_dim={observation_dim(env)}, indicators {list(INDICATORS)}); "
        "re-loaded and checked against the env: compatible"
    )
    rb = make_replay_buffer(cfg, disc2, device)  # the reward is recomputed at sample time
    rb.extend(last_batch.reshape(-1))
    sample = rb.sample()
    print(
        f"  replay buffer with StageRewardTransform: sampled 256 transitions, reward range "
        f"[{sample['next', 'reward'].min():+.4f}, {sample['next', 'reward'].max():+.4f}] "
        f"(env's own sparse reward is replaced at sample time)"
    )
    print(f"done in {time.perf_counter() - t_start:.1f} s")


if __name__ == "__main__":
    main()
