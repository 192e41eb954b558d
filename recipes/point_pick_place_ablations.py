"""The appendix E.2 ablations on point pick-and-place (issue 20): drs vs gail_stages vs one_stage.

Per seed: learn each reward on the TRAIN variant with the same 100 scripted demos
(``drs-learn task=point_pick_place_train reward=<r> demos=...``; one-stage DrS reads the
demos without their two indicator columns, its env has none), then reuse each learned
reward, frozen, with a fresh agent on the TEST variant, beside the fixed ``sparse`` and
``semi_sparse`` baselines. Same SAC (``algo=sac_cpu``) and evaluation for every run.
``results.md`` in ``--out``: the learning phase (train variant) and the reuse phase (test
variant), greedy success mean +- std over seeds and the final per-stage reach rates.

The default budget is the point experiment's (``recipes/point_pick_place_experiment.py``):
learn 600k, reuse 500k env steps, i.e. 3 x (3 x 600k + 5 x 500k) = 12.9M env steps for
3 seeds, about 70 min over 2 idle cores at ~1500 env steps/s per process.

    .venv/bin/python recipes/point_pick_place_ablations.py --seeds 3
    .venv/bin/python recipes/point_pick_place_ablations.py --out DIR --report-only

``--report-only`` writes the tables from the runs already in ``--out`` (a run still
going, or cut short, is reported up to its last evaluation, and marked).
"""

from __future__ import annotations

import argparse
import os
import time
from datetime import datetime
from pathlib import Path

from _experiment import phase_overrides, read_eval, run_all, summary

LEARNED = ("drs", "gail_stages", "one_stage")
BASELINES = ("sparse", "semi_sparse")
REACH = ("eval/reach_grasped", "eval/reach_placed", "eval/success_rate")


def _demos(out: Path, n: int) -> dict[str, Path]:
    """The scripted train-variant demos, and the same rows without the indicator columns (one-stage)."""
    import torch
    from tensordict import TensorDict

    from torchrl_drs.envs.toy.point_pick_place import OBS_DIM, make_demos

    demos = make_demos(n, variant="train", seed=0)
    paths = {"staged": out / "demos.pt", "one_stage": out / "demos_one_stage.pt"}
    torch.save(demos.to_dict(), paths["staged"])
    no_indicators = TensorDict(
        observation=demos["observation"][..., :OBS_DIM],
        next=TensorDict(observation=demos["next", "observation"][..., :OBS_DIM]),
        batch_size=demos.batch_size,
    )
    torch.save(no_indicators.to_dict(), paths["one_stage"])
    return paths


def _runs(args: argparse.Namespace, out: Path, demos: dict[str, Path]):
    common = lambda steps, s: phase_overrides(  # noqa: E731
        "sac_cpu", s, steps, args.eval_every, args.eval_episodes, args.log_every, checkpoints=4
    )
    learn, reuse = {}, []
    for s in range(args.seeds):
        for r in args.learned:
            d = demos["one_stage" if r == "one_stage" else "staged"]
            learn[(r, s)] = (
                [
                    "task=point_pick_place_train",
                    f"reward={r}",
                    f"demos={d}",
                    "reward.disc.batch_size=256",
                    *common(args.learn_steps, s),
                ],
                out / f"learn-{r}-seed{s}",
            )
            ckpt = f"reward.checkpoint={out / f'learn-{r}-seed{s}' / 'reward.pt'}"
            reuse.append(
                (
                    (r, s),
                    [
                        "task=point_pick_place_test",
                        f"reward={r}",
                        ckpt,
                        *common(args.reuse_steps, s),
                    ],
                    out / f"reuse-test-{r}-seed{s}",
                )
            )
        for r in args.baselines:
            reuse.append(
                (
                    None,
                    ["task=point_pick_place_test", f"reward={r}", *common(args.reuse_steps, s)],
                    out / f"reuse-test-{r}-seed{s}",
                )
            )
    return learn, reuse


def _table(out: Path, prefix: str, rewards: list[str], seeds: list[int], budget: int) -> list[str]:
    curves, finals, notes = {}, {}, []
    for r in rewards:
        dirs = [out / f"{prefix}-{r}-seed{s}" for s in seeds]
        dirs = [d for d in dirs if (d / "metrics.csv").is_file() and read_eval(d)[0]]
        if not dirs:
            continue
        curves[r] = [read_eval(d) for d in dirs]
        # a one-stage run has no reach_<indicator> columns (its env has no indicators)
        finals[r] = {
            k.split("/")[-1]: [(read_eval(d, k)[1] or [float("nan")])[-1] for d in dirs]
            for k in REACH
        }
        for d in dirs:
            last = read_eval(d)[0][-1]
            if (prefix == "learn" and not (d / "reward.pt").is_file()) or last < budget - 1000:
                notes.append(f"{d.name}: cut short, last evaluation at {last} of {budget} steps")
    if not curves:
        return ["(no runs)"]
    lines = summary(curves, threshold=0.8, steps_label="env steps", finals=finals)
    per_seed = [
        f"- {r}: final success per seed "
        + ", ".join(f"{c[1][-1]:.2f} (at {c[0][-1]})" for c in runs)
        for r, runs in curves.items()
    ]
    return [*lines, "", *per_seed, *(["", *(f"- {n}" for n in notes)] if notes else [])]


def _spearman(x, y) -> float:
    """Rank correlation of two 1-D tensors (ties broken by order); NaN if either is constant."""
    if bool((x == x[0]).all()) or bool((y == y[0]).all()):
        return float("nan")
    rx, ry = (v.argsort().argsort().double() for v in (x, y))
    rx, ry = rx - rx.mean(), ry - ry.mean()
    return float((rx * ry).sum() / (rx.norm() * ry.norm()))


def reward_along_demos(artifact: Path, variant: str, episodes: int = 50) -> list[float]:
    """Per stage ``k < K``: how the frozen reward orders a successful episode's steps in time.

    On ``episodes`` scripted successful episodes of ``variant`` (seed 100, never seen while
    learning), the mean over (episode, stage-``k`` segment of at least 3 steps) of the rank
    correlation between the reward and the step index. 1: the reward rises steadily while
    the episode makes progress within the stage (what a dense reward adds to the stage
    index); 0: no order; NaN: constant within the stage. A diagnostic of this recipe, not
    a number of the paper.
    """
    import torch

    from torchrl_drs import load_reward
    from torchrl_drs.envs.toy.point_pick_place import OBS_DIM, make_demos
    from torchrl_drs.gail import gail_stage_reward
    from torchrl_drs.reward import stage_reward

    disc, meta = load_reward(artifact)
    demos = make_demos(episodes, variant=variant, seed=100)
    obs, stage = demos["next", "observation"], demos["next", "stage"].squeeze(-1)
    if meta["n_stages"] == 1:  # one-stage: no indicator columns, stage = success
        obs, stage = obs[..., :OBS_DIM], (stage == 3).long()
    if meta["formulation"] == "gail_stages":
        reward = gail_stage_reward(disc, obs, stage, meta.get("weight", 0.1))
    else:
        reward = stage_reward(disc, obs, stage, meta["formulation"])
    reward = reward.squeeze(-1)
    out = []
    for k in range(meta["n_stages"]):
        corr = []
        for e in range(episodes):
            seg = (demos["episode"] == e) & (stage == k)
            if int(seg.sum()) >= 3:
                corr.append(_spearman(reward[seg], torch.arange(int(seg.sum()))))
        vals = torch.tensor(corr, dtype=torch.float64)
        out.append(float(vals.nanmean()) if vals.numel() else float("nan"))
    return out


def _reward_table(out: Path, rewards: list[str], seeds: list[int]) -> list[str]:
    lines = [
        "| learned reward (seed) | variant | stage 0 | stage 1 | stage 2 |",
        "|---|---|---|---|---|",
    ]
    for r in rewards:
        for s in seeds:
            artifact = out / f"learn-{r}-seed{s}" / "reward.pt"
            if not artifact.is_file():
                continue
            for variant in ("train", "test"):
                cells = [f"{v:.2f}" for v in reward_along_demos(artifact, variant)]
                cells += ["-"] * (3 - len(cells))
                lines.append(f"| {r} ({s}) | {variant} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--demos", type=int, default=100, help="scripted success demos")
    parser.add_argument("--learn-steps", type=int, default=600_000)
    parser.add_argument("--reuse-steps", type=int, default=500_000)
    parser.add_argument("--eval-every", type=int, default=50_000)
    parser.add_argument("--eval-episodes", type=int, default=64)
    parser.add_argument("--log-every", type=int, default=25_000)
    parser.add_argument("--learned", type=lambda s: s.split(","), default=list(LEARNED))
    parser.add_argument("--baselines", type=lambda s: [x for x in s.split(",") if x],
                        default=list(BASELINES))  # fmt: skip
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args(argv)
    out = args.out or Path("outputs/point_pick_place_ablations") / datetime.now().strftime(
        "%Y-%m-%d_%H-%M-%S"
    )
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if not args.report_only:
        learn, reuse = _runs(args, out, _demos(out, args.demos))
        print(f"ablations -> {out}: {len(learn)} learning and {len(reuse)} reuse runs")
        run_all(args.jobs, learn, reuse)
    seeds = list(range(args.seeds))
    lines = [
        "## Learning phase (TRAIN variant): the learning agent's greedy success",
        "",
        *_table(out, "learn", args.learned, seeds, args.learn_steps),
        "",
        "## Reuse on the TEST variant: a fresh agent on each frozen reward",
        "",
        *_table(out, "reuse-test", [*args.learned, *args.baselines], seeds, args.reuse_steps),
        "",
        "## The learned rewards along scripted successful episodes (no RL)",
        "",
        "Rank correlation of the frozen reward with time within each stage of 50 scripted",
        "successful episodes per variant (`reward_along_demos`; 1 = rises steadily with",
        "progress, 0 = no order):",
        "",
        *_reward_table(out, args.learned, seeds),
    ]
    (out / "tables.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / 'tables.md'} in {(time.perf_counter() - t0) / 60:.1f} min")


if __name__ == "__main__":
    main()
