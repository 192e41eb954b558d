"""How the DrS learning loop's cost grows: env-steps/s against envs, stages, stage-buffer rows and replay rows.

Part 1 (the whole loop, ``torchrl_drs.trainer.train``, ``reward=drs``, ``phase=learn``,
on the point pick-and-place task, ``algo=sac_cpu`` sizes: UTD 1/16, 2x128, batch 256,
discriminator batch 256, one torch thread). Every run is a fresh ``train()`` in this
process, timed like ``bench_loop_limit.py`` (wall and CPU clocks stamped as the
metrics rows are written) over the steps after the discriminator has data (the
time limit is cut to ``--horizon`` steps so that episodes end, and the failure
buffer fills, early at every env count). Head early stop is off
(``reward.disc.threshold=1.0``). Sweeps, each from the base of 128 envs, K = 3 and
100 scripted demos (4,010 rows in ``B_K``):

- envs: 16 .. 1024 batched envs, one batched step per round (``train_every = num_envs``),
  the UTD kept (``num_envs / 16`` updates per round);
- K: the stage layouts the library lets the point task run: K = 1
  (``reward.one_stage=true``: success only, the DrS one-stage ablation) and K = 3
  (``grasped``, ``placed``, success). A task family owns its stage design
  (``validate_config`` refuses ``task.indicators`` that differ from the family's),
  so K = 2, 4, 5 are measured in part 2 only;
- stage-buffer rows: ``B_K`` holding 1k .. 2M rows (synthetic success states as the
  demos file; every buffer's capacity 2M rows, so only the rows held change).

Part 2 (components, synthetic data, obs 12, no env): time per call against K = 1 .. 5
(beyond the point task's 3: stage buffers and discriminator alone) of the
discriminator step as the trainer runs it (``RewardLearning.step``) and of the
sample-time reward on a batch of 256; against the rows held of a stage buffer
(1k .. 2M) of that step; and against the replay rows (10k .. 4M, the point task's
collector layout) of ``ReplayBuffer.sample()`` with the sample-time reward.

Runs are sequential (not interleaved), so the load other jobs put on the machine is
printed per run: compare rows measured at similar load. ``--plot PATH`` writes a png
of env-steps/s vs envs and vs stage-buffer rows (matplotlib).

Usage (about 5 minutes on an idle core)::

    OMP_NUM_THREADS=1 python benchmarks/bench_loop_scaling.py --plot benchmarks/loop_scaling.png
    OMP_NUM_THREADS=1 python benchmarks/bench_loop_scaling.py --skip-loop     # part 2 only, ~1 min

This is a script, not a test: it asserts nothing about speed.
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch
from _timing import OtherLoad
from bench_loop_limit import run_ours

ENVS = (16, 64, 128, 256, 1024)
STAGES = {1: ["reward.one_stage=true"], 3: []}
ROWS = (1_000, 10_000, 100_000, 1_000_000, 2_000_000)


def loop_rate(args, tmp: Path, name: str, n_envs: int, demos: Path, extra: list[str]) -> dict:
    horizon = args.horizon
    # updates start once the first episodes have ended (and the failure buffer has rows)
    starts = max(4096, (horizon + 1) * n_envs)
    log_every = max(1024, n_envs)
    measure_from = (starts // log_every + 2) * log_every
    run = argparse.Namespace(
        total_steps=measure_from + args.measure,
        log_every=log_every,
        measure_from=measure_from,
        disc_batch_size=256,
        seed=args.seed,
        ours_override=[
            f"algo.collector.num_envs={n_envs}",
            f"algo.collector.train_every={n_envs}",
            f"algo.collector.learning_starts={starts}",
            f"task.env.max_steps={horizon}",
            "reward.disc.capacity=2000000",
            *extra,
        ],
    )
    gc.collect()
    load = OtherLoad()
    res = run_ours(run, demos, tmp / name)
    res["load"] = load.cores()
    res["rate"] = res["steps"] / res["wall"]
    res["rate_cpu"] = res["steps"] / res["cpu"]
    print(
        f"  {name:<22} {res['rate']:7.0f} env-steps/s wall {res['rate_cpu']:7.0f} per CPU-s "
        f"(steps {measure_from}-{measure_from + args.measure}, disc in "
        f"{res['disc_windows']}/{res['windows']} windows; other jobs' load {res['load']:.2f})",
        flush=True,
    )
    return res


def write_demos(path: Path, rows: int, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(rows, 12, generator=g) * 2 - 1
    obs[:, -2:] = 1.0  # success states: both designed indicators hold
    torch.save({"next": {"observation": obs}}, path)


def part1(args, tmp: Path) -> dict[str, dict]:
    from torchrl_drs.envs.toy.point_pick_place import make_demos

    base_demos = tmp / "demos.pt"
    torch.save(make_demos(100).to_dict(), base_demos)
    out: dict[str, dict] = {}
    print("\nPart 1: train(), env-steps/s over the measured steps")
    for n in ENVS:
        out[f"envs={n}"] = loop_rate(args, tmp, f"envs={n}", n, base_demos, [])
    demo_obs = torch.load(base_demos, weights_only=True)["next"]["observation"]
    for k, extra in STAGES.items():
        if k != 3:  # K = 3 is the 128-env run above
            path = tmp / f"demos_K{k}.pt"  # the same states, with the K - 1 indicators kept
            torch.save({"next": {"observation": demo_obs[:, : 10 + k - 1].clone()}}, path)
            out[f"K={k}"] = loop_rate(args, tmp, f"K={k}", 128, path, extra)
    for rows in ROWS:
        path = tmp / f"demos{rows}.pt"
        write_demos(path, rows, args.seed)
        out[f"rows={rows}"] = loop_rate(args, tmp, f"B_K rows={rows}", 128, path, [])
        path.unlink()
    return out


# ------------------------------------------------------------------ part 2
def _median_ms(fn, calls: int, rounds: int = 5) -> float:
    for _ in range(3):
        fn()
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - t0) / calls * 1e3)
    return statistics.median(times)


def _filled_learning(n_stages: int, rows: int, obs_dim: int = 12):
    from omegaconf import OmegaConf
    from tensordict import TensorDict

    from torchrl_drs.builders import make_reward_learning
    from torchrl_drs.modules import StageDiscriminator

    disc = StageDiscriminator(obs_dim, n_stages)
    cfg = {"lr": 3e-4, "batch_size": 256, "threshold": 1.0, "min_episodes": 20, "capacity": rows}
    learning = make_reward_learning(
        OmegaConf.create({"phase": "learn", "reward": {"formulation": "drs", "disc": cfg}}),
        disc,
        torch.device("cpu"),
    )
    per = max(1, rows // (n_stages + 1))  # one episode of constant stage j per buffer B_j
    done = torch.zeros(n_stages + 1, per, 1, dtype=torch.bool)
    done[:, -1] = True
    learning.buffers.extend(
        TensorDict(
            next=TensorDict(
                observation=torch.randn(n_stages + 1, per, obs_dim),
                stage=torch.arange(n_stages + 1)[:, None, None].expand(n_stages + 1, per, 1),
                done=done,
                batch_size=[n_stages + 1, per],
            ),
            batch_size=[n_stages + 1, per],
        )
    )
    return learning, disc


def part2(args) -> None:
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from torchrl_drs.reward import StageRewardTransform, stage_reward

    load = OtherLoad()
    print("\nPart 2: components, ms per call (median of 5 blocks)")
    print(f"  {'K':>3} {'disc step (trainer)':>20} {'reward, batch 256':>18}")
    for k in range(1, 6):
        learning, disc = _filled_learning(k, 40_000)
        disc.trained[:] = True
        obs, stage = torch.randn(256, 12), torch.randint(0, k + 1, (256, 1))
        step = _median_ms(learning.step, 40)
        rew = _median_ms(lambda d=disc, o=obs, s=stage: stage_reward(d, o, s), 200)
        print(f"  {k:>3} {step:20.3f} {rew:18.3f}")
    print(f"\n  {'stage-buffer rows':>18} {'disc step, K=3':>15}")
    for rows in ROWS:
        learning, _ = _filled_learning(3, rows)
        print(f"  {rows:>18} {_median_ms(learning.step, 40):15.3f}")
        del learning
    print(f"\n  {'replay rows':>12} {'rb.sample() + reward':>21}")
    disc = _filled_learning(3, 1_000)[1]
    disc.trained[:] = True
    for rows in (10_000, 100_000, 1_000_000, 4_000_000):
        g = torch.Generator().manual_seed(0)
        flag = torch.zeros(rows, 1, dtype=torch.bool)
        td = TensorDict(  # the point task's collector layout (21 leaves)
            observation=torch.randn(rows, 12, generator=g),
            action=torch.rand(rows, 3, generator=g),
            loc=torch.zeros(rows, 3),
            scale=torch.ones(rows, 3),
            stage=torch.zeros(rows, 1, dtype=torch.long),
            done=flag,
            terminated=flag.clone(),
            truncated=flag.clone(),
            is_grasped=torch.zeros(rows, dtype=torch.bool),
            is_placed=torch.zeros(rows, dtype=torch.bool),
            success=torch.zeros(rows, dtype=torch.bool),
            collector=TensorDict(traj_ids=torch.zeros(rows, dtype=torch.long), batch_size=[rows]),
            next=TensorDict(
                observation=torch.randn(rows, 12, generator=g),
                stage=torch.randint(0, 4, (rows, 1), generator=g),
                reward=torch.zeros(rows, 1),
                done=flag.clone(),
                terminated=flag.clone(),
                truncated=flag.clone(),
                is_grasped=torch.zeros(rows, dtype=torch.bool),
                is_placed=torch.zeros(rows, dtype=torch.bool),
                success=torch.zeros(rows, dtype=torch.bool),
                batch_size=[rows],
            ),
            batch_size=[rows],
        )
        rb = ReplayBuffer(storage=LazyTensorStorage(rows), batch_size=256)
        rb.extend(td)
        del td
        rb.append_transform(StageRewardTransform(disc))
        print(f"  {rows:>12} {_median_ms(rb.sample, 200):21.3f}")
        del rb
        gc.collect()
    print(f"  (other jobs' load {load.cores():.2f} cores)")


def plot(results: dict[str, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, prefix, values, label in (
        (axes[0], "envs=", ENVS, "batched envs"),
        (axes[1], "rows=", ROWS, "rows held in the stage buffer B_K"),
    ):
        xs = [v for v in values if f"{prefix}{v}" in results]
        for key, style, name in (("rate", "o-", "wall"), ("rate_cpu", "s--", "per CPU-second")):
            ax.plot(xs, [results[f"{prefix}{v}"][key] for v in xs], style, label=name)
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("env steps / s (DrS learning loop)")
    axes[0].legend()
    fig.suptitle(
        "train(), point pick-and-place, algo=sac_cpu sizes, reward=drs, 1 thread", fontsize=9
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"plot: {path}")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--measure", type=int, default=6144, help="env steps measured per run")
    parser.add_argument("--horizon", type=int, default=20, help="task.env.max_steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-loop", action="store_true")
    parser.add_argument("--skip-components", action="store_true")
    parser.add_argument("--plot", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"os.cpu_count()={os.cpu_count()}, torch threads={torch.get_num_threads()}, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, torch {torch.__version__}"
    )
    t0 = time.perf_counter()
    if not args.skip_loop:
        with tempfile.TemporaryDirectory(prefix="loop-scaling-") as tmp:
            results = part1(args, Path(tmp))
        if args.plot:
            plot(results, args.plot)
    if not args.skip_components:
        part2(args)
    print(f"({(time.perf_counter() - t0) / 60:.1f} min)")


if __name__ == "__main__":
    main()
