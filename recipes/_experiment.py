"""What the experiment drivers share: running a phase, reading curves, the summary table, plots.

Kept beside the drivers (not in the package): it is recipe code, built on the public
``torchrl_drs.trainer.train`` entry point and the ``metrics.csv`` every run writes.
"""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

Curve = tuple[list[int], list[float]]


def job(phase: str, overrides: list[str], run_dir: str) -> str:
    """Run one ``drs-learn`` (``phase="learn"``) or ``drs-reuse`` run in this process."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch
    from hydra import compose, initialize_config_module

    from torchrl_drs.config import check_overrides
    from torchrl_drs.trainer import train

    torch.set_num_threads(1)
    check_overrides(overrides)
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(phase, overrides=overrides)
    t0 = time.perf_counter()
    train(cfg, run_dir)
    return f"{run_dir} ({time.perf_counter() - t0:.0f} s)"


def phase_overrides(
    algo: str,
    seed: int,
    steps: int,
    eval_every: int,
    eval_episodes: int,
    log_every: int,
    checkpoints: int = 1,
) -> list[str]:
    """The overrides every experiment run shares: agent, seed, budget, evaluation, logging."""
    return [
        f"algo={algo}",
        f"seed={seed}",
        f"total_steps={steps}",
        f"eval.every={eval_every}",
        f"eval.episodes={eval_episodes}",
        f"eval.num_envs={eval_episodes}",
        f"log_every={log_every}",
        f"checkpoint.every={max(steps // checkpoints, 1)}",
        "progress=false",
    ]


def run_all(
    jobs: int,
    learn: dict[int, tuple[list[str], Path]],
    reuse: Sequence[tuple[int | None, list[str], Path]],
    log: Callable[[str], None] = print,
) -> None:
    """Run learning runs and reuse runs over ``jobs`` processes.

    ``learn`` maps a seed to (overrides, run dir); each reuse run is (seed whose learned
    reward it needs, or None; overrides; run dir). Reuse runs that need no learned
    reward start at once beside the learning runs; the others start when their
    learning run has finished, so no core waits for the slowest learning run.
    """
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        learned: dict[int, Future] = {
            s: pool.submit(job, "learn", o, str(d)) for s, (o, d) in learn.items()
        }
        started = [pool.submit(job, "reuse", o, str(d)) for s, o, d in reuse if s is None]
        waiting = [(s, o, d) for s, o, d in reuse if s is not None]
        for s, fut in learned.items():
            log(f"  learned {fut.result()}")
            started += [pool.submit(job, "reuse", o, str(d)) for t, o, d in waiting if t == s]
        for fut in started:
            log(f"  reused {fut.result()}")


def read_eval(run_dir: Path, key: str = "eval/success_rate") -> Curve:
    """Steps and values of one evaluation column of a run's ``metrics.csv``."""
    steps: list[int] = []
    values: list[float] = []
    with (run_dir / "metrics.csv").open() as f:
        for row in csv.DictReader(f):
            if row.get(key):
                s = int(row["step"])
                if steps and s == steps[-1]:  # the final evaluation repeats the last step
                    values[-1] = float(row[key])
                    continue
                steps.append(s)
                values.append(float(row[key]))
    return steps, values


def summary(
    curves: dict[str, list[Curve]],
    threshold: float,
    steps_label: str = "env steps",
    finals: dict[str, dict[str, list[float]]] | None = None,
) -> list[str]:
    """Markdown: mean +- std per evaluation, then final / steps to ``threshold`` / AUC / drop.

    ``finals`` optionally maps a reward to extra final-evaluation columns (e.g. stage
    reach rates) listed per seed-mean in a third table.
    """
    import torch

    def ms(v: torch.Tensor) -> str:
        return f"{v.mean():.2f} +- {v.std(unbiased=False):.2f}"

    pct = f"{threshold:.0%}"
    some = next(iter(curves.values()))[0][0]
    lines = [f"| {steps_label} | " + " | ".join(curves) + " |", "|" + "---|" * (len(curves) + 1)]
    for i, step in enumerate(some):
        cells = [
            ms(torch.tensor([r[1][i] for r in runs if i < len(r[1])])) for runs in curves.values()
        ]
        lines.append(f"| {step} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"| reward | final success | steps to {pct} (per seed) | area under curve | largest drop below {pct} after reaching it |",
        "|---|---|---|---|---|",
    ]
    for name, runs in curves.items():
        final = torch.tensor([r[1][-1] for r in runs])
        reach = [next((s for s, v in zip(*r, strict=True) if v >= threshold), None) for r in runs]
        auc = torch.tensor([sum(r[1]) / len(r[1]) for r in runs])
        drops = []  # how far below the threshold a seed falls after first reaching it
        for _, vals in runs:
            first = next((i for i, v in enumerate(vals) if v >= threshold), None)
            drops.append(0.0 if first is None else max(0.0, threshold - min(vals[first:])))
        lines.append(
            f"| {name} | {ms(final)} | {', '.join('never' if s is None else str(s) for s in reach)} | "
            f"{ms(auc)} | {', '.join(f'{d:.2f}' for d in drops)} |"
        )
    if finals:
        cols = list(next(iter(finals.values())))
        lines += [
            "",
            "| reward (final evaluation) | " + " | ".join(cols) + " |",
            "|" + "---|" * (len(cols) + 1),
        ]
        for name, per_col in finals.items():
            lines.append(
                f"| {name} | " + " | ".join(ms(torch.tensor(per_col[c])) for c in cols) + " |"
            )
    return lines


def plot_curves(curves: dict[str, list[Curve]], path: Path, title: str, xlabel: str) -> None:
    """Mean +- std of each reward's success curve over seeds (like the paper's figures)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, runs in curves.items():
        n = min(len(r[1]) for r in runs)
        steps = runs[0][0][:n]
        v = torch.tensor([r[1][:n] for r in runs])
        m, s = v.mean(0), v.std(0, unbiased=False)
        ax.plot(steps, m, label=name)
        ax.fill_between(steps, (m - s).clamp(0, 1), (m + s).clamp(0, 1), alpha=0.2)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("greedy success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"{title} (mean +- std, {len(next(iter(curves.values())))} seeds)", fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
