"""The point pick-and-place experiment (issue 9): 3-stage DrS with SAC, on a CPU.

Runs, with the same SAC agent and hyperparameters for every reward
(``conf/algo/sac_cpu.yaml``, fixed before any comparison):

1. scripted success demos on the TRAIN variant (``make_demos``, default 100), stored
   once as ``demos.pt`` in the output folder;
2. DrS reward learning on the train variant with those demos in the top stage
   buffer (``drs-learn task=point_pick_place_train``), one run per seed;
3. reuse on the TEST variant (smaller grasp radius, heavier object with inertia;
   never seen while learning), a fresh agent per seed and reward:
   ``drs`` (the reward learned with the same seed, frozen), ``sparse``,
   ``semi_sparse``, ``dense`` (hand-written, normalised) and ``stage_offset`` (the
   DrS formula without its discriminator term, the clean control);
4. reuse on the TRAIN variant with ``--train-rewards`` (default drs, stage_offset);
5. ``results.md``: greedy success (``--eval-episodes`` episodes per evaluation)
   against env steps, mean +- std over seeds; final success, steps to 80%, area under
   the curve, largest drop; final per-stage reach rates; ``curves_test.png`` and
   ``curves_train.png``.

Runs go in parallel over ``--jobs`` processes (one torch thread each); reuse runs that
need no learned reward start beside the learning runs.

    .venv/bin/python recipes/point_pick_place_experiment.py            # the default budget
    .venv/bin/python recipes/point_pick_place_experiment.py --help
"""

from __future__ import annotations

import argparse
import os
import time
from datetime import datetime
from pathlib import Path

from _experiment import phase_overrides, plot_curves, read_eval, run_all, summary

TEST_REWARDS = ("drs", "sparse", "semi_sparse", "dense", "stage_offset")
TRAIN_REWARDS = ("drs", "stage_offset")
REACH = ("eval/reach_grasped", "eval/reach_placed", "eval/success_rate")


def _overrides(args: argparse.Namespace, phase: str, seed: int) -> list[str]:
    steps = args.learn_steps if phase == "learn" else args.reuse_steps
    return phase_overrides(
        "sac_cpu", seed, steps, args.eval_every, args.eval_episodes, args.log_every, checkpoints=4
    )


def _reuse_runs(out: Path, args, variant: str, rewards: list[str], seeds: list[int]):
    runs = []
    for name in rewards:
        for s in seeds:
            ckpt = (
                [f"reward.checkpoint={out / f'learn-seed{s}' / 'reward.pt'}"]
                if name == "drs"
                else []
            )
            runs.append(
                (
                    s if name == "drs" else None,
                    [
                        f"task=point_pick_place_{variant}",
                        f"reward={name}",
                        *ckpt,
                        *_overrides(args, "reuse", s),
                    ],
                    out / f"reuse-{variant}-{name}-seed{s}",
                )
            )
    return runs


def _report(out: Path, variant: str, rewards: list[str], seeds: list[int]) -> list[str]:
    dirs = {name: [out / f"reuse-{variant}-{name}-seed{s}" for s in seeds] for name in rewards}
    curves = {name: [read_eval(d) for d in ds] for name, ds in dirs.items()}
    finals = {
        name: {k.split("/")[-1]: [read_eval(d, k)[1][-1] for d in ds] for k in REACH}
        for name, ds in dirs.items()
    }
    plot_curves(
        curves,
        out / f"curves_{variant}.png",
        f"Point pick-and-place, reuse on the {variant} variant",
        f"env steps on the {variant} variant",
    )
    return [
        f"## Reuse on the {variant.upper()} variant",
        "",
        *summary(curves, threshold=0.8, steps_label="env steps", finals=finals),
        "",
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--demos", type=int, default=100, help="scripted success demos")
    parser.add_argument("--learn-steps", type=int, default=600_000)
    parser.add_argument("--reuse-steps", type=int, default=500_000)
    parser.add_argument("--eval-every", type=int, default=50_000)
    parser.add_argument("--eval-episodes", type=int, default=64)
    parser.add_argument("--log-every", type=int, default=25_000)
    parser.add_argument("--rewards", default=",".join(TEST_REWARDS), help="reuse on test")
    parser.add_argument(
        "--train-rewards", default=",".join(TRAIN_REWARDS), help="reuse on train ('' skips)"
    )
    parser.add_argument(
        "--jobs", type=int, default=min(2, os.cpu_count() or 1), help="parallel runs"
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="default: outputs/point_pick_place/<time>"
    )
    args = parser.parse_args(argv)
    out = args.out or Path("outputs/point_pick_place") / datetime.now().strftime(
        "%Y-%m-%d_%H-%M-%S"
    )
    out.mkdir(parents=True, exist_ok=True)
    test_rewards = [r for r in args.rewards.split(",") if r]
    train_rewards = [r for r in args.train_rewards.split(",") if r]
    seeds = list(range(args.seeds))
    need_learn = "drs" in test_rewards + train_rewards
    n_reuse = len(test_rewards) + len(train_rewards)
    total = args.seeds * (args.learn_steps * need_learn + args.reuse_steps * n_reuse)
    print(
        f"point pick-and-place experiment -> {out}: {args.seeds} seeds, learn {args.learn_steps} steps "
        f"on train ({args.demos} demos), reuse {args.reuse_steps} steps on test with {test_rewards} "
        f"and on train with {train_rewards}; {total} env steps over {args.jobs} processes"
    )
    t0 = time.perf_counter()

    demos_path = out / "demos.pt"
    if need_learn:
        import torch

        from torchrl_drs.envs.toy.point_pick_place import make_demos

        torch.save(make_demos(args.demos, variant="train", seed=0).to_dict(), demos_path)
    learn = {
        s: (
            [
                "task=point_pick_place_train",
                "reward=drs",
                f"demos={demos_path}",
                "reward.disc.batch_size=256",
                *_overrides(args, "learn", s),
            ],
            out / f"learn-seed{s}",
        )
        for s in seeds
        if need_learn
    }
    reuse = _reuse_runs(out, args, "test", test_rewards, seeds)
    reuse += _reuse_runs(out, args, "train", train_rewards, seeds)
    run_all(args.jobs, learn, reuse)

    lines = ["# Point pick-and-place experiment", ""]
    if need_learn:
        lines += ["Learning phase (train variant), final greedy success per seed: "]
        lines[-1] += ", ".join(f"{read_eval(out / f'learn-seed{s}')[1][-1]:.2f}" for s in seeds)
        lines.append("")
    if test_rewards:
        lines += _report(out, "test", test_rewards, seeds)
    if train_rewards:
        lines += _report(out, "train", train_rewards, seeds)
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(
        f"wrote {out / 'results.md'} and curves_*.png in {(time.perf_counter() - t0) / 60:.1f} min"
    )


if __name__ == "__main__":
    main()
