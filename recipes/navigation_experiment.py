"""The navigation experiment (paper appendix G.1): learn a reward on map A, reuse it on map B.

Runs, with the same DQN agent and hyperparameters for every reward
(``conf/algo/dqn.yaml``, fixed before any comparison):

1. one-stage DrS reward learning on map A (``drs-learn task=navigation_train``), one
   run per seed;
2. reuse on map B (``drs-reuse task=navigation_test``), a fresh agent per seed, with
   - ``drs``: the reward learned on A with the same seed (frozen),
   - ``sparse``: the env's success reward,
   - ``stage_offset``: the DrS formula without its discriminator term (``k/K - 2``),
     which shows what the discriminator itself contributes;
3. a table of greedy success on B (the same ``--eval-episodes`` episodes each time)
   against env steps, mean +- std over seeds; final success, steps to 90%, area under
   the curve and the largest drop after first reaching 90% (stability); two pictures in
   the output folder: ``curves.png`` (mean +- std, like the paper's Fig. 13) and
   ``reward_map.png`` (the learned reward on map B per cell and per action, like Fig. 14).

Runs go in parallel over ``--jobs`` processes (one torch thread each).

    .venv/bin/python recipes/navigation_experiment.py            # the default budget
    .venv/bin/python recipes/navigation_experiment.py --help
"""

from __future__ import annotations

import argparse
import os
import time
from datetime import datetime
from pathlib import Path

from _experiment import phase_overrides, plot_curves, read_eval, run_all, summary

REWARDS = ("drs", "sparse", "stage_offset")


def _overrides(args: argparse.Namespace, phase: str, seed: int) -> list[str]:
    steps = args.learn_steps if phase == "learn" else args.reuse_steps
    return phase_overrides("dqn", seed, steps, args.eval_every, args.eval_episodes, args.eval_every)


def _plot_reward_map(reward_path: Path, path: Path, goal: tuple[int, int] = (8, 13)) -> None:
    """The learned reward r(s') of moving from each cell with each action, on map B, for one goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from torchrl_drs import load_reward, stage_reward
    from torchrl_drs.envs.toy.navigation import ACTIONS, MAPS, next_cell, observation_of, wall_grid

    disc, _ = load_reward(reward_path)
    walls = wall_grid(MAPS["B"])
    ys, xs = torch.meshgrid(torch.arange(17), torch.arange(17), indexing="ij")
    cells = torch.stack([xs, ys], -1)  # [17, 17, 2] as (x, y)
    goal_t = torch.tensor(goal)
    fig, axes = plt.subplots(1, len(ACTIONS), figsize=(3.2 * len(ACTIONS), 3.4))
    for a, (ax, name) in enumerate(zip(axes, ACTIONS, strict=True)):
        nxt = next_cell(cells, torch.full(cells.shape[:-1], a), walls)
        obs = observation_of(nxt, goal_t.expand_as(nxt), walls)
        stage = (nxt == goal_t).all(-1).long()
        r = stage_reward(disc, obs, stage).squeeze(-1)
        r = torch.where(walls, float("nan"), r)
        im = ax.imshow(r.numpy(), origin="lower", cmap="viridis")
        ax.plot(*goal, marker="*", color="red", markersize=10)
        ax.set_title(f"action {name}")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(im, ax=axes, shrink=0.8, label="learned reward r(s')")
    fig.suptitle(f"Reward learned on map A, drawn on map B (gates x={MAPS['B']}), goal at {goal}")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--learn-steps", type=int, default=300_000)
    parser.add_argument("--reuse-steps", type=int, default=200_000)
    parser.add_argument("--eval-every", type=int, default=20_000)
    parser.add_argument("--eval-episodes", type=int, default=500)
    parser.add_argument(
        "--rewards", default=",".join(REWARDS), help="reuse rewards, comma separated"
    )
    parser.add_argument(
        "--jobs", type=int, default=min(2, os.cpu_count() or 1), help="parallel runs"
    )
    parser.add_argument("--out", type=Path, default=None, help="default: outputs/navigation/<time>")
    args = parser.parse_args(argv)
    out = args.out or Path("outputs/navigation") / datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    out.mkdir(parents=True, exist_ok=True)
    rewards = [r for r in args.rewards.split(",") if r]
    seeds = list(range(args.seeds))
    t0 = time.perf_counter()
    total = args.seeds * (args.learn_steps * ("drs" in rewards) + args.reuse_steps * len(rewards))
    print(
        f"navigation experiment -> {out}: {args.seeds} seeds, learn {args.learn_steps} steps on map A, "
        f"reuse {args.reuse_steps} steps on map B with {rewards}; {total} env steps over {args.jobs} processes"
    )

    learn = {
        s: (
            ["task=navigation_train", "reward=drs", *_overrides(args, "learn", s)],
            out / f"learn-seed{s}",
        )
        for s in seeds
        if "drs" in rewards
    }
    reuse = [
        (
            s if name == "drs" else None,
            [
                "task=navigation_test",
                f"reward={name}",
                *(
                    [f"reward.checkpoint={out / f'learn-seed{s}' / 'reward.pt'}"]
                    if name == "drs"
                    else []
                ),
                *_overrides(args, "reuse", s),
            ],
            out / f"reuse-{name}-seed{s}",
        )
        for name in rewards
        for s in seeds
    ]
    run_all(args.jobs, learn, reuse)

    curves = {name: [read_eval(out / f"reuse-{name}-seed{s}") for s in seeds] for name in rewards}
    lines = summary(curves, threshold=0.9, steps_label="env steps on B")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    plot_curves(curves, out / "curves.png", "Navigation, reuse on map B", "env steps on map B")
    if "drs" in rewards:
        _plot_reward_map(out / "learn-seed0" / "reward.pt", out / "reward_map.png")
    print(
        f"\nwrote {out / 'results.md'}, {out / 'curves.png'}"
        + (f", {out / 'reward_map.png'}" if "drs" in rewards else "")
        + f" in {(time.perf_counter() - t0) / 60:.1f} min"
    )


if __name__ == "__main__":
    main()
