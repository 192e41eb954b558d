"""One rate column of several runs' ``metrics.csv`` as curves, grouped by label, and as a table.

``drs-compare`` plots its own sweeps (``curves_<variant>.png``). Runs started one by one
(``drs-reuse ...`` with different rewards, seeds or checkouts) are grouped here
instead: each ``LABEL=RUN[,RUN...]`` argument names one curve, the mean +- std over its
runs (:func:`torchrl_drs.comparison_report.plot_curves`). A run is its directory or
its ``metrics.csv`` (a copy kept with published results). The column must hold rates
in ``[0, 1]``: the greedy evaluation's ``eval/success_rate`` (the default), or a
training window's ``train/success_rate``, ``train/reach_grasped``, ... (one value per
``log_every`` window, over the episodes that ended in it). The runs of one curve must
be logged at the same steps (one may stop early); curves may differ (e.g. a learning run
stopped off the evaluation grid), each then has its own rows. It also prints each
curve's points as a table (mean +- std over the label's runs; ``n/a`` where a curve has
no point)::

    OMP_NUM_THREADS=1 python recipes/plot_runs.py --key train/success_rate --max-step 200000 \\
        --title "pick_place_test objects=generated_sized, demos in the batches" \\
        --out curves.png "DrS=metrics_drs_s0.csv,metrics_drs_s1.csv" "dense=metrics_dense_s0.csv"

The figures in ``recipes/results/pick_place/results.md`` name the command that drew them.

Examples:
    >>> import csv, tempfile
    >>> from pathlib import Path
    >>> d = Path(tempfile.mkdtemp())
    >>> for name, values in (("a", [0.0, 0.5]), ("b", [0.0, 0.25]), ("c", [0.0, 0.0])):
    ...     with (d / f"{name}.csv").open("w", newline="") as f:
    ...         csv.writer(f).writerows([["step", "train/success_rate"],
    ...                                  [10, values[0]], [20, values[1]]])
    >>> table = main(["--key", "train/success_rate", "--out", str(d / "c.png"),
    ...               f"first={d}/a.csv,{d}/b.csv", f"second={d}/c.csv"])
    | env steps | first | second |
    |---|---|---|
    | 10 | 0.00 +- 0.00 | 0.00 +- 0.00 |
    | 20 | 0.38 +- 0.12 | 0.00 +- 0.00 |
    >>> (d / "c.png").stat().st_size > 0
    True
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from torchrl_drs.comparison_report import Curve, curve_table, plot_curves, read_eval


def parse_group(arg: str) -> tuple[str, list[Path]]:
    """``LABEL=RUN[,RUN...]`` -> the label and its runs (each a run directory or a ``metrics.csv``).

    Examples:
        >>> parse_group("DrS=run0,run1")
        ('DrS', [PosixPath('run0'), PosixPath('run1')])
        >>> parse_group("run0")
        Traceback (most recent call last):
        ...
        ValueError: a curve is LABEL=RUN[,RUN...] (e.g. DrS=runs/drs_s0,runs/drs_s1), got 'run0'
    """
    label, sep, runs = arg.partition("=")
    paths = [Path(r) for r in runs.split(",") if r]
    if not sep or not label or not paths:
        raise ValueError(
            f"a curve is LABEL=RUN[,RUN...] (e.g. DrS=runs/drs_s0,runs/drs_s1), got {arg!r}"
        )
    return label, paths


def read_curve(run: Path, key: str, max_step: int | None = None) -> Curve:
    """The ``key`` column of one run, up to ``max_step``; refuses a missing column or values outside ``[0, 1]``.

    Examples:
        >>> import csv, tempfile
        >>> from pathlib import Path
        >>> p = Path(tempfile.mkdtemp()) / "metrics.csv"
        >>> with p.open("w", newline="") as f:
        ...     csv.writer(f).writerows([["step", "eval/success_rate", "train/loss"],
        ...                              [0, 0.0, ""], [10, 0.5, 2.0], [20, 1.0, ""]])
        >>> read_curve(p, "eval/success_rate", max_step=10)
        ([0, 10], [0.0, 0.5])
        >>> read_curve(p, "train/loss")
        Traceback (most recent call last):
        ...
        ValueError: ... column 'train/loss' holds values outside [0, 1] (2.0 at step 10); plot a rate ...
    """
    if not (run.is_file() or (run / "metrics.csv").is_file()):
        raise FileNotFoundError(f"{run}: no metrics.csv (give a run directory or its metrics.csv)")
    steps, values = read_eval(run, key)
    if not steps:
        raise ValueError(
            f"{run}: no values in column {key!r} (is it a column of this run's metrics.csv?)"
        )
    for s, v in zip(steps, values, strict=True):
        if not 0.0 <= v <= 1.0:
            raise ValueError(
                f"{run}: column {key!r} holds values outside [0, 1] ({v} at step {s}); "
                "plot a rate (eval/success_rate, train/success_rate, train/reach_<stage>)"
            )
    if max_step is not None:
        kept = [i for i, s in enumerate(steps) if s <= max_step]
        steps, values = [steps[i] for i in kept], [values[i] for i in kept]
    return steps, values


def main(argv: Sequence[str] | None = None) -> list[str]:
    """Draws the curves (``--out``), prints their table and returns its lines.

    Examples:
        >>> main(["--out", "x.png", "runs/drs_s0"])  # a curve needs its label
        Traceback (most recent call last):
        ...
        ValueError: a curve is LABEL=RUN[,RUN...] (e.g. DrS=runs/drs_s0,runs/drs_s1), got 'runs/drs_s0'
        >>> main(["--out", "x.png", "DrS=runs/drs_s0", "DrS=runs/drs_s1"])
        Traceback (most recent call last):
        ...
        ValueError: the label 'DrS' is given twice: put all its runs in one LABEL=RUN,RUN
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "curves", nargs="+", help="LABEL=RUN[,RUN...]: one curve, the mean over its runs"
    )
    parser.add_argument("--key", default="eval/success_rate", help="the column (a rate in [0, 1])")
    parser.add_argument("--out", type=Path, required=True, help="the .png to write")
    parser.add_argument("--title", default="", help="the figure's title")
    parser.add_argument("--ylabel", default=None, help="defaults to the column's name")
    parser.add_argument("--max-step", type=int, default=None, help="cut every run at this env step")
    parser.add_argument(
        "--ymax",
        type=float,
        default=1.0,
        help="top of the y axis (default 1; e.g. 0.2 for low curves)",
    )
    args = parser.parse_args(argv)
    groups: dict[str, list[Path]] = {}
    for label, runs in map(parse_group, args.curves):
        if label in groups:
            raise ValueError(
                f"the label {label!r} is given twice: put all its runs in one LABEL=RUN,RUN"
            )
        groups[label] = runs
    curves = {
        label: [read_curve(r, args.key, args.max_step) for r in runs]
        for label, runs in groups.items()
    }
    for label, runs in curves.items():  # a curve is a mean over its runs, step by step
        first = runs[0][0]
        for run, (steps, _) in zip(groups[label], runs, strict=True):
            if steps != first[: len(steps)] and first != steps[: len(first)]:
                raise ValueError(
                    f"{run}: logged at other steps than {groups[label][0]} ({steps[:4]}... vs "
                    f"{first[:4]}...); the runs of one curve ({label!r}) need the same "
                    "eval.every / log_every (curves of their own may differ)"
                )
    plot_curves(
        curves, args.out, args.title or args.key, ylabel=args.ylabel or args.key, ymax=args.ymax
    )
    table = curve_table(curves)
    print("\n".join(table))
    return table


if __name__ == "__main__":
    main()
