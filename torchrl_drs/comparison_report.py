"""The report of a comparison sweep (``drs-compare``): one table, the curves, the reward pictures.

:func:`write_report` reads every job folder of a sweep (``job.json`` and the
``metrics.csv`` of its runs, see :mod:`torchrl_drs.comparison`) and writes into the
sweep folder

- ``results.md``: per variant, greedy success against env steps (mean +- std over
  seeds), then per reward the final success, the steps to each threshold (per seed),
  the area under the success curve and the final per-stage reach rates; the learning
  phase's final success; an *effect* paragraph comparing each learned reward with each
  baseline seed by seed, which names the seeds that do not show the difference;
- ``rows.json``: the same numbers, machine-readable (what the published-row check reads);
- ``curves_<variant>.png``: mean +- std success curves;
- the reward pictures of each learned reward (seed of the first job): the learned
  reward along demo and random-policy episodes, per stage
  (:func:`~torchrl_drs.inspection.inspect_artifact`), and for a family in
  :data:`REWARD_PICTURES` its own picture (navigation: the reward map).

:class:`CompareReport` is the Hydra callback that calls it when a sweep ends; with
``publish=<folder>`` the report is also copied there with the exact command and the
commit it was measured at.

Examples:
    >>> curves = {"drs": [([0, 10, 20], [0.0, 0.5, 1.0])], "sparse": [([0, 10, 20], [0.0, 0.0, 0.0])]}
    >>> print(metric_table(curves, thresholds=(0.5,))[2])
    | drs | 1.00 +- 0.00 | 10 | 0.50 +- 0.00 |
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from torchrl_drs.comparison import (
    DONE,
    JOB_FILE,
    LEARN_DIR,
    compose_phase,
    git_commit,
    reuse_dir,
)

__all__ = [
    "REWARD_PICTURES",
    "CompareReport",
    "Curve",
    "area_under_curve",
    "effect_lines",
    "fingerprint",
    "git_commit",
    "measured_at",
    "metric_table",
    "plot_curves",
    "plot_navigation_reward_map",
    "read_eval",
    "read_jobs",
    "runs_wall_s",
    "steps_to",
    "write_report",
]

Curve = tuple[list[int], list[float]]


# --------------------------------------------------------------------- reading
def _metrics_csv(run_dir: str | Path) -> Path:
    """A run's ``metrics.csv``: ``run_dir`` is its directory or the ``.csv`` itself."""
    path = Path(run_dir)
    return path if path.is_file() else path / "metrics.csv"


def read_eval(run_dir: str | Path, key: str = "eval/success_rate") -> Curve:
    """Steps and values of one evaluation column of a run's ``metrics.csv``.

    ``run_dir`` is the run's directory or the ``.csv`` itself (a copy kept with
    published results). The final evaluation, logged at the same step as the last
    periodic one, replaces it.

    Examples:
        >>> import tempfile
        >>> run = Path(tempfile.mkdtemp())
        >>> rows = [["step", "train/loss", "eval/success_rate"],
        ...         [0, "", 0.0], [500, 1.5, ""], [1000, "", 0.5], [1000, "", 0.625]]
        >>> with (run / "metrics.csv").open("w", newline="") as f:
        ...     csv.writer(f).writerows(rows)
        >>> read_eval(run)  # the final evaluation at step 1000 replaces the periodic one
        ([0, 1000], [0.0, 0.625])
        >>> read_eval(run, "train/loss")
        ([500], [1.5])
    """
    steps: list[int] = []
    values: list[float] = []
    with _metrics_csv(run_dir).open() as f:
        for row in csv.DictReader(f):
            if row.get(key):
                s = int(row["step"])
                if steps and s == steps[-1]:
                    values[-1] = float(row[key])
                    continue
                steps.append(s)
                values.append(float(row[key]))
    return steps, values


def fingerprint(run_dir: str | Path) -> dict[str, float]:
    """Per training column of a run's ``metrics.csv`` (``train/*``, ``disc/*``), the sum over its rows.

    Losses, sampled rewards and discriminator statistics change with any change of a
    run's numerics, long before its success rates do: what the published-row check
    compares besides the table. ``run_dir`` is the run's directory or its ``.csv``, as
    for :func:`read_eval`.

    Examples:
        >>> import tempfile
        >>> run = Path(tempfile.mkdtemp())
        >>> rows = [["step", "train/loss", "disc/acc", "eval/success_rate"],
        ...         [0, 2.0, 0.5, 0.0], [500, 1.5, "", 0.25]]
        >>> with (run / "metrics.csv").open("w", newline="") as f:
        ...     csv.writer(f).writerows(rows)
        >>> fingerprint(run)
        {'train/loss': 3.5, 'disc/acc': 0.5}
    """
    sums: dict[str, float] = {}
    with _metrics_csv(run_dir).open() as f:
        for row in csv.DictReader(f):
            for key, value in row.items():
                if key.startswith(("train/", "disc/")) and value:
                    sums[key] = sums.get(key, 0.0) + float(value)
    return sums


def read_jobs(sweep_dir: str | Path) -> list[dict[str, Any]]:
    """The ``job.json`` of every job folder of a sweep, in the sweep's job order.

    Examples:
        >>> import tempfile
        >>> sweep = Path(tempfile.mkdtemp())
        >>> for num, (reward, seed) in enumerate([("drs", 0), ("sparse", 0), ("drs", 1)]):
        ...     (sweep / f"{reward}-seed{seed}").mkdir()
        ...     _ = (sweep / f"{reward}-seed{seed}" / JOB_FILE).write_text(
        ...         json.dumps({"job_num": num, "reward": reward, "seed": seed}))
        >>> [(j["reward"], j["seed"], j["dir"].name) for j in read_jobs(sweep)]
        [('drs', 0, 'drs-seed0'), ('sparse', 0, 'sparse-seed0'), ('drs', 1, 'drs-seed1')]
        >>> read_jobs(sweep / "drs-seed0")
        Traceback (most recent call last):
        ...
        FileNotFoundError: .../drs-seed0: no job folder with job.json; is it a drs-compare sweep folder?
    """
    jobs = []
    for path in sorted(Path(sweep_dir).glob(f"*/{JOB_FILE}")):
        job = json.loads(path.read_text())
        job["dir"] = path.parent
        jobs.append(job)
    if not jobs:
        raise FileNotFoundError(
            f"{sweep_dir}: no job folder with {JOB_FILE}; is it a drs-compare sweep folder?"
        )
    return sorted(jobs, key=lambda j: (j["job_num"], j["reward"], j["seed"]))


def _finished_phases(job: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The ``done.json`` of each finished phase of a job (none for a job without a folder)."""
    if not job.get("dir"):
        return []
    return [json.loads(p.read_text()) for p in sorted(Path(job["dir"]).glob(f"*/{DONE}"))]


def runs_wall_s(jobs: Sequence[Mapping[str, Any]]) -> float:
    """The summed wall time of a sweep's finished phases, as each one's ``done.json`` records it.

    The cost of the experiment however many invocations it took (a rerun skips the
    finished phases in seconds). A phase resumed after a stop records the wall time of
    its last process only, so this is a lower bound then.

    Examples:
        >>> import json, tempfile
        >>> from pathlib import Path
        >>> job = Path(tempfile.mkdtemp())
        >>> (job / "learn").mkdir()
        >>> _ = (job / "learn" / "done.json").write_text(json.dumps({"wall_s": 90.0}))
        >>> runs_wall_s([{"dir": job}])
        90.0
    """
    return sum(float(d.get("wall_s") or 0.0) for job in jobs for d in _finished_phases(job))


# --------------------------------------------------------------------- numbers
def _ms(values: Sequence[float], digits: int = 2) -> str:
    if any(math.isnan(v) for v in values):
        return "n/a"  # e.g. the stage reach of a one-stage run (its env has no indicators)
    n = len(values)
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / n)
    return f"{mean:.{digits}f} +- {std:.{digits}f}"


def _last(curve: Curve) -> float:
    """The last value of a curve; NaN for a column the run did not log."""
    return curve[1][-1] if curve[1] else math.nan


def steps_to(curve: Curve, threshold: float) -> int | None:
    """The first evaluation step at which success reached ``threshold`` (``None``: never).

    Examples:
        >>> steps_to(([0, 10, 20], [0.1, 0.6, 0.9]), 0.5), steps_to(([0, 10], [0.0, 0.2]), 0.5)
        (10, None)
    """
    return next((s for s, v in zip(*curve, strict=True) if v >= threshold), None)


def area_under_curve(curve: Curve) -> float:
    """The mean greedy success over the evaluations (1.0: solved from the first one).

    Examples:
        >>> area_under_curve(([0, 10, 20, 30], [0.0, 0.5, 1.0, 1.0]))
        0.625
    """
    return sum(curve[1]) / len(curve[1])


def metric_table(
    curves: Mapping[str, Sequence[Curve]],
    thresholds: Sequence[float] = (0.5, 0.8),
    reach: Mapping[str, Mapping[str, Sequence[float]]] | None = None,
) -> list[str]:
    """Markdown: per reward, final success, steps to each threshold (per seed), AUC, final reach.

    ``reach`` maps a reward to its final per-stage reach rates (stage -> one value per seed).

    Examples:
        >>> curves = {"drs": [([0, 10, 20], [0.0, 0.5, 1.0]), ([0, 10, 20], [0.0, 0.0, 0.5])],
        ...           "sparse": [([0, 10, 20], [0.0, 0.0, 0.0]), ([0, 10, 20], [0.0, 0.0, 0.0])]}
        >>> reach = {"drs": {"grasped": [1.0, 0.75]}, "sparse": {"grasped": [0.25, 0.0]}}
        >>> for line in metric_table(curves, thresholds=(0.5,), reach=reach):
        ...     print(line)
        | reward | final success | steps to 50% (per seed) | area under curve | final reach grasped |
        |---|---|---|---|---|
        | drs | 0.75 +- 0.25 | 10, 20 | 0.33 +- 0.17 | 0.88 +- 0.12 |
        | sparse | 0.00 +- 0.00 | never, never | 0.00 +- 0.00 | 0.12 +- 0.12 |
    """
    stages = list(next(iter(reach.values()))) if reach else []
    head = ["reward", "final success"]
    head += [f"steps to {t:.0%} (per seed)" for t in thresholds]
    head += ["area under curve", *(f"final reach {s}" for s in stages)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, runs in curves.items():
        cells = [name, _ms([r[1][-1] for r in runs])]
        for t in thresholds:
            cells.append(", ".join(str(steps_to(r, t) or "never") for r in runs))
        cells.append(_ms([area_under_curve(r) for r in runs]))
        cells += [_ms(reach[name][s]) for s in stages] if reach else []
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def curve_table(curves: Mapping[str, Sequence[Curve]], steps_label: str = "env steps") -> list[str]:
    """Markdown: mean +- std success over seeds at each evaluation step.

    One row per step that any run logged; a cell averages the runs of its curve that
    logged that step, and reads ``n/a`` where none did (e.g. curves evaluated at other
    steps, or a run stopped early).

    Examples:
        >>> curve_table({"drs": [([0, 10], [0.0, 1.0])]})[2]
        '| 0 | 0.00 +- 0.00 |'
        >>> curve_table({"a": [([0, 10], [0.0, 1.0]), ([0, 10], [0.0, 0.5])], "b": [([0, 5], [0.0, 0.5])]})[2:]
        ['| 0 | 0.00 +- 0.00 | 0.00 +- 0.00 |', '| 5 | n/a | 0.50 +- 0.00 |', '| 10 | 0.75 +- 0.25 | n/a |']
    """
    steps = sorted({s for runs in curves.values() for r in runs for s in r[0]})
    at_step = [[dict(zip(*r, strict=True)) for r in runs] for runs in curves.values()]
    lines = [f"| {steps_label} | " + " | ".join(curves) + " |", "|" + "---|" * (len(curves) + 1)]
    for step in steps:
        cells = [_ms([d[step] for d in runs if step in d] or [math.nan]) for runs in at_step]
        lines.append(f"| {step} | " + " | ".join(cells) + " |")
    return lines


def effect_lines(
    scores: Mapping[str, Sequence[float]],
    seeds: Sequence[int],
    learned: Sequence[str],
    measure: str = "final success",
    margin: float = 0.1,
) -> list[str]:
    """Each learned reward against each baseline on one per-seed ``measure``, paired by seed.

    ``scores`` maps a reward to its value of the measure per seed (in ``seeds`` order).
    A seed *shows the effect* when the learned reward beats the baseline by at least
    ``margin`` there; the seeds that do not are named, and with one seed the line says
    that one seed cannot tell the effect from seed noise.

    Examples:
        >>> scores = {"drs": [0.9, 0.05], "sparse": [0.0, 0.0]}
        >>> print(effect_lines(scores, [0, 1], ["drs"])[0])
        - drs vs sparse, final success: +0.48 +- 0.42 (paired by seed); shown in 1 of 2 seeds (seed 1 alone does not show it: 0.05 vs 0.00, a difference under 0.1)
        >>> print(effect_lines({"drs": [0.0], "dense": [1.0]}, [0], ["drs"])[0])
        - drs vs dense, final success: -1.00 +- 0.00 (paired by seed); shown in 0 of 1 seeds (seed 0 alone does not show it: 0.00 vs 1.00, dense ahead by 1.00). One seed: too few to tell the effect from seed noise (use more seeds)
    """
    out = []
    for lname in learned:
        for bname in scores:
            if bname in learned:
                continue
            pairs = list(zip(scores[lname], scores[bname], strict=True))
            if any(math.isnan(a) or math.isnan(b) for a, b in pairs):
                continue  # not measured for one of them (e.g. stage reach of a one-stage run)
            weak = [(s, a, b) for s, (a, b) in zip(seeds, pairs, strict=True) if a - b < margin]
            line = (
                f"- {lname} vs {bname}, {measure}: {_signed([a - b for a, b in pairs])} "
                f"(paired by seed); shown in {len(pairs) - len(weak)} of {len(pairs)} seeds"
            )
            if weak:
                notes = [
                    f"seed {s} alone does not show it: {a:.2f} vs {b:.2f}, "
                    + (
                        f"{bname} ahead by {b - a:.2f}"
                        if b - a >= margin
                        else f"a difference under {margin:g}"
                    )
                    for s, a, b in weak
                ]
                line += " (" + "; ".join(notes) + ")"
            if len(pairs) == 1:
                line += ". One seed: too few to tell the effect from seed noise (use more seeds)"
            out.append(line)
    return out


def _signed(values: Sequence[float]) -> str:
    n = len(values)
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / n)
    return f"{mean:+.2f} +- {std:.2f}"


# --------------------------------------------------------------------- pictures
def plot_curves(
    curves: Mapping[str, Sequence[Curve]],
    path: str | Path,
    title: str,
    ylabel: str = "greedy success rate",
    ymax: float = 1.0,
) -> Path:
    """Mean +- std of each reward's greedy success curve over seeds (like the paper's figures).

    Each reward's runs are cut to the shortest of them. Where the rewards have different
    numbers of runs, the legend gives each its count (the title otherwise; "one run
    each" when no curve has a spread). ``ymax`` is the top of the y axis (a rate's 1 by
    default; lower it to read curves that stay low).

    Examples:
        >>> import tempfile
        >>> curves = {"drs": [([0, 10, 20], [0.0, 0.5, 1.0]), ([0, 10, 20], [0.0, 0.25, 0.75])],
        ...           "sparse": [([0, 10, 20], [0.0, 0.0, 0.0]), ([0, 10, 20], [0.0, 0.0, 0.25])]}
        >>> png = plot_curves(curves, Path(tempfile.mkdtemp()) / "curves_test.png", "point_pick_place")
        >>> png.name, png.stat().st_size > 0
        ('curves_test.png', True)
    """
    if not 0.0 < ymax <= 1.0:
        raise ValueError(f"plot_curves: ymax must be in (0, 1] (the curves are rates), got {ymax}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    def seeds(n: int) -> str:
        return f"{n} seed{'s' if n != 1 else ''}"

    counts = {len(runs) for runs in curves.values()}
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, runs in curves.items():
        n = min(len(r[1]) for r in runs)
        steps = runs[0][0][:n]
        v = torch.tensor([r[1][:n] for r in runs])
        m, s = v.mean(0), v.std(0, unbiased=False)
        ax.plot(steps, m, label=name if len(counts) == 1 else f"{name} ({seeds(len(runs))})")
        ax.fill_between(steps, (m - s).clamp(0, 1), (m + s).clamp(0, 1), alpha=0.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel(ylabel)
    ax.set_ylim(-0.02 * ymax, 1.02 * ymax)
    if counts == {1}:  # no spread to show: each curve is one run
        runs_note = "one run each"
    else:
        runs_note = "mean +- std, " + (
            seeds(counts.pop()) if len(counts) == 1 else "per legend entry"
        )
    ax.set_title(f"{title} ({runs_note})", fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_navigation_reward_map(
    reward_path: str | Path, path: str | Path, goal: tuple[int, int] = (8, 13)
) -> Path:
    """The learned reward r(s') of moving from each cell of map B with each action, for one goal.

    Examples:
        >>> import tempfile
        >>> from torchrl_drs import StageDiscriminator, save_reward
        >>> d = Path(tempfile.mkdtemp())
        >>> reward = save_reward(d / "reward.pt", StageDiscriminator(13, 1).mark_all_trained(),
        ...                      task_family="navigation")  # navigation: 13 features, K=1
        >>> png = plot_navigation_reward_map(reward, d / "reward_map.png")
        >>> png.name, png.stat().st_size > 0
        ('reward_map.png', True)
    """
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
        im = ax.imshow(r.detach().numpy(), origin="lower", cmap="viridis")
        ax.plot(*goal, marker="*", color="red", markersize=10)
        ax.set_title(f"action {name}")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(im, ax=axes, shrink=0.8, label="learned reward r(s')")
    fig.suptitle(f"Reward learned on map A, drawn on map B (gates x={MAPS['B']}), goal at {goal}")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


#: Family -> its own reward picture ``(reward.pt, out.png) -> out.png``, beside the inspection.
REWARD_PICTURES: dict[str, Callable[[Path, Path], Path]] = {
    "navigation": plot_navigation_reward_map,
}


def _reward_pictures(job: dict[str, Any], out: Path, episodes: int) -> list[Path]:
    """The pictures of one learned reward: the inspection on each variant, the family's own."""
    from torchrl_drs.artifact import load_reward
    from torchrl_drs.inspection import inspect_artifact
    from torchrl_drs.trainer import validate_config

    artifact = Path(job["dir"]) / LEARN_DIR / "reward.pt"
    stem = f"reward_{job['reward']}_seed{job['seed']}"
    pictures = []
    formulation = load_reward(artifact)[1].get("formulation", "drs")
    if formulation == "gail_stages":  # the inspection draws stage_reward formulations only
        print(f"[drs-compare] no reward pictures of {job['reward']} ({formulation}): not supported")
        return pictures
    for variant in job["variants"]:
        cfg = compose_phase("learn", [f"task={job['tasks'][variant]}", f"reward={job['reward']}"])
        validate_config(cfg)
        report = inspect_artifact(
            artifact,
            cfg=cfg,
            demos=job.get("demos"),
            episodes=episodes,
            out=out / f"{stem}_{variant}",
            verbose=False,
        )
        target = out / f"{stem}_{variant}.png"
        shutil.copyfile(report.png, target)
        pictures.append(target)
        pictures += [out / f"{stem}_{variant}" / "inspect.md"]
    draw = REWARD_PICTURES.get(job["family"])
    if draw is not None:
        pictures.append(draw(artifact, out / f"{stem}_map.png"))
    return pictures


# --------------------------------------------------------------------- the report
def measured_at(jobs: Sequence[Mapping[str, Any]]) -> str:
    """Which commit the jobs' runs ran at, as each phase recorded it, not the code writing the report.

    Each finished phase's ``done.json`` holds the commit of the process that finished
    it; a phase without one (written before it was recorded) counts as its job's
    ``job.json`` ``commit``, the commit of the invocation that last wrote the job file.

    Examples:
        >>> measured_at([{"commit": "abc"}, {"commit": "abc"}])
        'Measured at commit abc'
        >>> measured_at([{"commit": "abc"}, {"commit": "def"}, {}])
        'Measured at commits abc, def and an unrecorded one (the runs differ: see each done.json)'
    """
    commits: set[str] = set()
    unrecorded = False
    for job in jobs:
        recorded = [d.get("commit") for d in _finished_phases(job)] or [None]
        for commit in (c or job.get("commit") for c in recorded):
            if commit:
                commits.add(commit)
            else:
                unrecorded = True
    if not commits:
        return (
            "The jobs do not record the commit they ran at (job.json files from before it "
            f"was recorded); this report was written at commit {git_commit()}"
        )
    ordered = sorted(commits)
    if len(ordered) == 1 and not unrecorded:
        return f"Measured at commit {ordered[0]}"
    listed = ", ".join(ordered) + (" and an unrecorded one" if unrecorded else "")
    return f"Measured at commits {listed} (the runs differ: see each done.json)"


def write_report(
    sweep_dir: str | Path,
    *,
    publish: str | Path | None = None,
    command: str | None = None,
    wall_s: float | None = None,
    pictures: bool = True,
    verbose: bool = True,
) -> Path:
    """Writes ``results.md``, ``rows.json``, the curves and pictures of a sweep; returns ``results.md``.

    Args:
        sweep_dir: the sweep folder (``hydra.sweep.dir`` of a ``drs-compare`` run).
        publish: a folder (e.g. ``recipes/results/<family>``) to copy the report into.
        command: the command that made the sweep, written at the top of the report.
        wall_s: the sweep's wall time, written beside the command.
        pictures: draw the reward pictures (needs the learned rewards' task envs).
        verbose: print the report.

    Examples:
        >>> write_report("outputs/compare/point_pick_place/2026-01-01_00-00-00")  # doctest: +SKIP

        A sweep of two baseline rewards, one seed, reused on the test variant:

        >>> import tempfile
        >>> sweep = Path(tempfile.mkdtemp())
        >>> config = {"agent": "sac_cpu", "tasks": {"train": "point_pick_place_train"},
        ...     "demos": {"count": 0}, "learn": {"steps": 0}, "reuse": {"steps": 20},
        ...     "eval": {"episodes": 8, "every": 10}, "thresholds": [0.5]}
        >>> for num, (reward, curve) in enumerate([("dense", [0.0, 0.5, 1.0]), ("sparse", [0.0, 0.0, 0.25])]):
        ...     job = sweep / f"{reward}-seed0"
        ...     (job / "reuse-test").mkdir(parents=True)
        ...     with (job / "reuse-test" / "metrics.csv").open("w", newline="") as f:
        ...         csv.writer(f).writerows([["step", "eval/success_rate"], *zip([0, 10, 20], curve)])
        ...     _ = (job / JOB_FILE).write_text(json.dumps({"family": "point_pick_place",
        ...         "reward": reward, "seed": 0, "job_num": num, "learned": False,
        ...         "variants": ["test"], "tasks": {"test": "point_pick_place_test"},
        ...         "config": config, "commit": "abc1234"}))
        >>> results = write_report(sweep, pictures=False, verbose=False)
        >>> for line in results.read_text().splitlines():
        ...     if line.startswith("| "):
        ...         print(line)
        | reward | final success | steps to 50% (per seed) | area under curve | final reach grasped | final reach placed |
        | dense | 1.00 +- 0.00 | 10 | 0.50 +- 0.00 | n/a | n/a |
        | sparse | 0.25 +- 0.00 | never | 0.08 +- 0.00 | n/a | n/a |
        | env steps | dense | sparse |
        | 0 | 0.00 +- 0.00 | 0.00 +- 0.00 |
        | 10 | 0.50 +- 0.00 | 0.00 +- 0.00 |
        | 20 | 1.00 +- 0.00 | 0.25 +- 0.00 |
        >>> sorted(p.name for p in sweep.iterdir() if p.is_file())
        ['curves_test.png', 'results.md', 'rows.json']
    """
    sweep_dir = Path(sweep_dir)
    jobs = read_jobs(sweep_dir)
    first = jobs[0]["config"]
    family = jobs[0]["family"]
    thresholds = [float(t) for t in first.get("thresholds", (0.5, 0.8))]
    rewards = list(dict.fromkeys(j["reward"] for j in jobs))
    seeds = sorted({j["seed"] for j in jobs})
    learned = [r for r in rewards if any(j["learned"] for j in jobs if j["reward"] == r)]
    variants = list(dict.fromkeys(v for j in jobs for v in j["variants"]))
    by = {(j["reward"], j["seed"]): j for j in jobs}
    missing = [f"{r}-seed{s}" for r in rewards for s in seeds if (r, s) not in by]
    if missing:
        raise FileNotFoundError(f"{sweep_dir}: jobs without results: {missing}")
    from torchrl_drs.envs.family import get_family

    stage_names = get_family(family).stage_names
    lines = [f"# Comparison on the {family} family", ""]
    if command:
        # a rerun that skips finished phases takes seconds: its own wall time alone
        # would read as the cost of the experiment
        times = [f"this invocation {wall_s / 60:.1f} min"] if wall_s else []
        if run_s := runs_wall_s(jobs):
            times.append(f"the runs {run_s / 60:.1f} min in all, each phase timed by its done.json")
        lines += [
            "Command" + (f" ({'; '.join(times)})" if times else "") + ":",
            "",
            f"    {command}",
            "",
        ]
    demos = first["demos"]
    if demos.get("path"):
        demo_text = f"the demos of `{demos['path']}`"
    else:
        demo_text = f"{demos.get('count') or 0} scripted demos"
    learning = (
        f"learning {first['learn']['steps']} env steps on `{first['tasks']['train']}` with "
        f"{demo_text}; "
        if learned
        else ""
    )
    lines += [
        f"{measured_at(jobs)}; {len(seeds)} seed{'s' if len(seeds) != 1 else ''} "
        f"({', '.join(map(str, seeds))}); agent `algo={first['agent']}` for every reward; "
        f"{learning}reuse {first['reuse']['steps']} env steps per variant with a fresh "
        f"agent; greedy evaluation on {first['eval']['episodes']} episodes every "
        f"{first['eval']['every']} env steps.",
        "",
    ]
    rows: dict[str, Any] = {"family": family, "seeds": seeds, "learn": {}, "variants": {}}
    for name in learned:
        finals = [read_eval(by[name, s]["dir"] / LEARN_DIR)[1][-1] for s in seeds]
        rows["learn"][name] = {
            "final": finals,
            "fingerprint": [fingerprint(by[name, s]["dir"] / LEARN_DIR) for s in seeds],
        }
        lines.append(
            f"Learning phase ({name}, train variant), final greedy success per seed: "
            + ", ".join(f"{v:.2f}" for v in finals)
        )
    lines.append("")
    written = []
    for variant in variants:
        names = [r for r in rewards if variant in by[r, seeds[0]]["variants"]]
        dirs = {r: [by[r, s]["dir"] / reuse_dir(variant) for s in seeds] for r in names}
        curves = {r: [read_eval(d) for d in ds] for r, ds in dirs.items()}
        keys = [f"eval/reach_{s}" for s in stage_names[:-1]] + ["eval/success_rate"]
        reach = {
            r: {
                k.split("/")[-1].removeprefix("reach_"): [_last(read_eval(d, k)) for d in ds]
                for k in keys[:-1]
            }
            for r, ds in dirs.items()
        }
        task = by[names[0], seeds[0]]["tasks"][variant]
        lines += [f"## Reuse on the {variant} variant (`{task}`)", ""]
        lines += metric_table(curves, thresholds, reach if keys[:-1] else None)
        lines += ["", "Effect:", ""]
        mine = [r for r in learned if r in names]
        if not mine or len(mine) == len(names):
            lines.append(
                "- no comparison: the sweep has "
                + ("no learned reward" if not mine else "no baseline reward")
                + " (list one in `rewards=`, e.g. `rewards=drs,sparse`)"
            )
        margin = float(first.get("effect_margin", 0.1))
        finals = {r: [c[1][-1] for c in curves[r]] for r in names}
        lines += effect_lines(finals, seeds, mine, "final success", margin)
        if keys[:-1]:  # the mean of the final reach rates of all K stages (success included)
            progress = {
                r: [
                    (sum(reach[r][k][i] for k in reach[r]) + finals[r][i]) / (len(reach[r]) + 1)
                    for i in range(len(seeds))
                ]
                for r in names
            }
            lines += effect_lines(
                progress, seeds, mine, "final stage progress (mean reach of the K stages)", margin
            )
        # the env's own return where it reports one (HalfCheetah: the human reward)
        env_return = {
            r: [_last(read_eval(d, "eval/env_return")) for d in ds] for r, ds in dirs.items()
        }
        has_env_return = all(not math.isnan(v) for vs in env_return.values() for v in vs)
        if has_env_return:
            lines += [
                "",
                "Final env return (the env's own reward, whatever reward trained the agent):",
                "",
            ]
            for r, vs in env_return.items():
                lines.append(f"- {r}: {_ms(vs, 1)} ({', '.join(f'{v:.1f}' for v in vs)})")
        lines += ["", "Greedy success against env steps:", ""]
        lines += curve_table(curves)
        png = plot_curves(curves, sweep_dir / f"curves_{variant}.png", f"{family}, reuse on {task}")
        written.append(png)
        lines += ["", f"![reuse on the {variant} variant]({png.name})", ""]
        rows["variants"][variant] = {
            r: {
                "final": [c[1][-1] for c in curves[r]],
                "auc": [area_under_curve(c) for c in curves[r]],
                "steps": curves[r][0][0],
                "curves": [c[1] for c in curves[r]],
                "reach": reach[r],
                **({"env_return": env_return[r]} if has_env_return else {}),
                "fingerprint": [fingerprint(d) for d in dirs[r]],
            }
            for r in names
        }
    if pictures:
        for name in learned:
            job = by[name, seeds[0]]
            pics = _reward_pictures(job, sweep_dir, int(first.get("inspect_episodes", 16)))
            written += pics
            along = "demo and random-policy" if job.get("demos") else "random-policy"
            pngs = [f"![{p.stem}]({p.name})" for p in pics if p.suffix == ".png"]
            lines += [
                f"Learned reward `{name}` (seed {job['seed']}) along {along} episodes, per stage:"
                if pngs
                else f"Learned reward `{name}`: no pictures (its formulation is not drawn).",
                "",
                *pngs,
                "",
            ]
    results = sweep_dir / "results.md"
    results.write_text("\n".join(lines) + "\n")
    (sweep_dir / "rows.json").write_text(json.dumps(rows, indent=1))
    if verbose:
        print("\n".join(line for line in lines if not line.startswith("![")))
        print(
            f"[drs-compare] wrote {results}, rows.json and {len(written)} pictures in {sweep_dir}"
        )
    if publish is not None:
        dest = Path(publish)
        dest.mkdir(parents=True, exist_ok=True)
        for path in [results, sweep_dir / "rows.json", *written]:
            if path.suffix in (".md", ".json", ".png") and path.parent == sweep_dir:
                shutil.copyfile(path, dest / path.name)
        print(f"[drs-compare] published to {dest}")
    return results


class CompareReport(Callback):
    """The Hydra callback of ``drs-compare``: writes the report when the sweep ends.

    Examples:
        >>> CompareReport().on_multirun_start  # doctest: +ELLIPSIS
        <bound method Callback.on_multirun_start of ...>
    """

    def __init__(self) -> None:
        import time

        self._t0 = time.perf_counter()

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        """Writes the sweep's report (:func:`write_report`) with the command that made it and its wall time."""
        import time

        # the launcher and its settings belong to the command; the sweep folder does not
        own = [
            o
            for o in config.hydra.overrides.hydra
            if not o.startswith(("hydra.mode=", "hydra.sweep.dir="))
        ]
        overrides = [*own, *config.hydra.overrides.task]
        command = "drs-compare " + " ".join(overrides) if overrides else "drs-compare"
        write_report(
            config.hydra.sweep.dir,
            publish=config.get("publish"),
            command=command,
            wall_s=time.perf_counter() - self._t0,
            pictures=bool(config.get("pictures", True)),
        )
