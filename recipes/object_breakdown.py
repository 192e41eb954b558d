"""A learned pick-and-place reward and an agent's progress, per object and object size.

For each task given (default: the training and the test objects), rolls ``--episodes``
greedy episodes of a trained agent, one object per episode (new objects every round,
as the trainer's evaluation loads them), and records per episode: the object, its size
(bounding-box height, smaller horizontal extent) and mass, the highest stage reached,
and the learned reward's heads along the episode:

- ``h0_floor``: the share of the stage-0 states where head 0 (grasp) is at its floor
  (``tanh D_0 < -0.99``);
- ``h0_pre_grasp``: the mean ``tanh D_0`` over the last 3 stage-0 states before the
  first grasp (episodes that grasp after step 0);
- ``h1_floor``: the share of the stage-1 states (grasped, not placed) where head 1
  is at its floor.

It prints one table grouped by task and object height (the same bins for every task,
so objects of the same size on either set sit in one column) and, with ``--csv``,
writes every episode's row. Same-size objects behaving alike on both sets point at
size, not shape, as what separates them. The generated object sets differ in size by
construction (``object_size_table`` below prints both): the training primitives'
median height is 5.0 cm and mass 43 g, the test convex shapes' 3.5 cm and 5 g.

    OMP_NUM_THREADS=1 python recipes/object_breakdown.py <learning run>/reward.pt \\
        --agent <learning run> --episodes 128 --csv objects.csv \\
        --task pick_place_train --task pick_place_test --task "pick_place_test objects=generated_sized"

The per-size table in ``recipes/results/pick_place/results.md`` ("A second learning seed,
and the reward and policy per object size") is its output.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Sequence
from typing import Any

import torch

from torchrl_drs.artifact import load_reward
from torchrl_drs.builders import make_env
from torchrl_drs.inspection import agent_policy, compose_task_config
from torchrl_drs.modules import StageDiscriminator
from torchrl_drs.rollouts import rollout_first_episodes

#: object-height bin edges (m): below 3 cm, 3-4.5 cm, 4.5 cm and above
HEIGHT_BINS = (0.03, 0.045)
FLOOR = -0.99


def object_sizes(table: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per model: ``height`` and ``width`` (bounding-box z and smaller xy extent, m), ``mass`` (kg).

    Args:
        table: an object set's model table (``info_pick_v0.json``: ``bbox``, ``mass``).

    Examples:
        >>> table = {"a": {"bbox": {"min": [-0.01, -0.02, -0.03], "max": [0.01, 0.02, 0.03]}, "mass": 0.05}}
        >>> object_sizes(table)["a"]
        {'height': 0.06, 'width': 0.02, 'mass': 0.05}
    """
    out = {}
    for model, meta in table.items():
        lo, hi = meta["bbox"]["min"], meta["bbox"]["max"]
        ext = [round(b - a, 6) for a, b in zip(lo, hi, strict=True)]
        out[model] = {
            "height": ext[2],
            "width": min(ext[:2]),
            "mass": float(meta.get("mass", math.nan)),
        }
    return out


def object_size_table(sizes: dict[str, dict[str, dict[str, float]]]) -> str:
    """Markdown: quartiles of height, width and mass per object set.

    Examples:
        >>> s = {"a": {"height": 0.05, "width": 0.04, "mass": 0.04}, "b": {"height": 0.03, "width": 0.02, "mass": 0.01}}
        >>> print(object_size_table({"train": s}).splitlines()[2])
        | train | 2 | 3.0 / 3.5 / 4.0 / 4.5 / 5.0 | 2.0 / 2.5 / 3.0 / 3.5 / 4.0 | 10 / 18 / 25 / 32 / 40 |
    """
    lines = [
        "| object set | objects | height (cm): min / q1 / median / q3 / max | width (cm) | mass (g) |",
        "|---|---|---|---|---|",
    ]
    for name, table in sizes.items():
        cols = []
        for key, scale, fmt in (
            ("height", 100, "{:.1f}"),
            ("width", 100, "{:.1f}"),
            ("mass", 1000, "{:.0f}"),
        ):
            x = torch.tensor([v[key] for v in table.values()], dtype=torch.float64) * scale
            q = torch.quantile(x, torch.tensor([0.0, 0.25, 0.5, 0.75, 1.0], dtype=torch.float64))
            cols.append(" / ".join(fmt.format(float(v)) for v in q))
        lines.append(f"| {name} | {len(table)} | " + " | ".join(cols) + " |")
    return "\n".join(lines)


def episode_rows(
    disc: StageDiscriminator,
    obs: torch.Tensor,
    stage: torch.Tensor,
    valid: torch.Tensor,
) -> list[dict[str, float]]:
    """Per episode: ``highest`` stage, ``h0_floor``, ``h0_pre_grasp``, ``h1_floor`` (NaN where undefined).

    Examples:
        >>> disc = StageDiscriminator(3, 3).mark_all_trained()
        >>> stage = torch.tensor([[0, 0, 0, 0, 1, 1], [0, 0, 0, 0, 0, 0]])
        >>> rows = episode_rows(disc, torch.zeros(2, 6, 3), stage, torch.ones(2, 6, dtype=torch.bool))
        >>> [r["highest"] for r in rows], math.isnan(rows[1]["h0_pre_grasp"])
        ([1, 0], True)
    """
    with torch.no_grad():
        h = torch.tanh(disc.logits(obs))  # [E, T, K]
    rows = []
    for e in range(obs.shape[0]):
        v, s = valid[e], stage[e]
        h0, at0 = h[e, :, 0], v & (s == 0)
        row: dict[str, float] = {"highest": int(torch.where(v, s, 0).max())}
        row["h0_floor"] = float((h0[at0] < FLOOR).float().mean()) if at0.any() else math.nan
        up = (v & (s >= 1)).nonzero()
        first = int(up[0]) if len(up) else -1
        row["h0_pre_grasp"] = float(h0[max(first - 3, 0) : first].mean()) if first > 0 else math.nan
        at1 = v & (s == 1)
        row["h1_floor"] = (
            float((h[e, :, 1][at1] < FLOOR).float().mean())
            if at1.any() and h.shape[-1] > 1
            else math.nan
        )
        rows.append(row)
    return rows


def _mean(xs: Sequence[float]) -> str:
    xs = [x for x in xs if not math.isnan(x)]
    return f"{sum(xs) / len(xs):.2f} ({len(xs)})" if xs else "-"


def height_bin(height: float) -> str:
    """The label of ``height``'s bin in :data:`HEIGHT_BINS`.

    Examples:
        >>> height_bin(0.02), height_bin(0.035), height_bin(0.05)
        ('< 3.0 cm', '3.0-4.5 cm', '>= 4.5 cm')
    """
    lo, hi = (100 * b for b in HEIGHT_BINS)
    if height < HEIGHT_BINS[0]:
        return f"< {lo:.1f} cm"
    return f"{lo:.1f}-{hi:.1f} cm" if height < HEIGHT_BINS[1] else f">= {hi:.1f} cm"


def breakdown_table(rows: list[dict[str, Any]], n_stages: int) -> str:
    """Markdown, one line per (task, height bin) and one per task: episodes, reach, heads.

    Examples:
        >>> rows = [{"task": "t", "model": "a", "height": 0.05, "highest": 3, "h0_floor": 0.5,
        ...          "h0_pre_grasp": 0.1, "h1_floor": 0.0}]
        >>> print(breakdown_table(rows, 3).splitlines()[2])
        | t | >= 4.5 cm | 1 | 1 | 1.00 | 1.00 | 0.50 (1) | 0.10 (1) | 0.00 (1) |
    """
    lines = [
        "| task | object height | episodes | objects | grasped | success | h0 floor share (episodes) "
        "| h0 before the grasp | h1 floor share |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    labels = [height_bin(0.0), height_bin(sum(HEIGHT_BINS) / 2), height_bin(1.0), "all"]
    for task in dict.fromkeys(r["task"] for r in rows):
        for label in labels:
            group = [
                r for r in rows if r["task"] == task and label in ("all", height_bin(r["height"]))
            ]
            if not group:
                continue
            lines.append(
                f"| {task} | {label} | {len(group)} | {len({r['model'] for r in group})} | "
                f"{sum(r['highest'] >= 1 for r in group) / len(group):.2f} | "
                f"{sum(r['highest'] >= n_stages for r in group) / len(group):.2f} | "
                f"{_mean([r['h0_floor'] for r in group])} | "
                f"{_mean([r['h0_pre_grasp'] for r in group])} | {_mean([r['h1_floor'] for r in group])} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reward", help="a pick-and-place reward artifact (reward.pt)")
    parser.add_argument("--agent", required=True, help="a drs-learn / drs-reuse run directory")
    parser.add_argument(
        "--task",
        action="append",
        default=None,
        help="a task config and optional Hydra overrides, e.g. 'pick_place_test "
        "objects=generated_sized'; repeatable (default: pick_place_train, pick_place_test)",
    )
    parser.add_argument("--episodes", type=int, default=64, help="episodes per task")
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--csv", default=None, help="write every episode's row here")
    args = parser.parse_args(argv)
    disc, meta = load_reward(args.reward)
    if meta.get("task_family") != "pick_place":
        parser.error(f"the reward's task family is {meta.get('task_family')!r}, not 'pick_place'")
    from torchrl_drs.envs.maniskill.tasks.pick_place import object_set

    rows: list[dict[str, Any]] = []
    sizes: dict[str, dict[str, dict[str, float]]] = {}
    for task in args.task or ["pick_place_train", "pick_place_test"]:
        name, *overrides = task.split()
        cfg = compose_task_config(name, overrides)
        if cfg.task.get("family") != "pick_place":
            parser.error(f"--task {task!r}: not a pick_place task")
        env_cfg = cfg.task.env
        table = object_set(env_cfg.objects, env_cfg.split, n=env_cfg.get("num_objects")).table
        sizes[task] = object_sizes(table)
        env = make_env(cfg, min(args.episodes, args.num_envs), seed=args.seed)
        try:
            torch.manual_seed(args.seed)
            policy = agent_policy(args.agent, "pick_place")(env)
            # new objects every round, as the trainer's evaluation loads them
            eps = rollout_first_episodes(
                env,
                policy,
                args.episodes,
                int(cfg.task.horizon),
                keys=[("next", "observation"), ("next", "stage")],
                new_models=True,
            )
        finally:
            env.close()
        obs = eps.rollout["next", "observation"].float()
        stage = eps.rollout["next", "stage"].reshape(eps.valid.shape).long()
        for model, row in zip(
            eps.model_ids, episode_rows(disc, obs, stage, eps.valid), strict=True
        ):
            rows.append({"task": task, "model": model, **sizes[task][model], **row})
    print(object_size_table(sizes))
    print()
    print(breakdown_table(rows, disc.n_stages))
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        print(f"wrote {args.csv} ({len(rows)} episodes)")


if __name__ == "__main__":
    main()
