"""Env-steps/s of the SAC training loop on HalfCheetah-v5, per algo configuration, side by side.

Each variant is a real ``drs-learn`` run (``torchrl_drs.trainer.train``: collector
over :class:`~torchrl_drs.envs.locomotion.halfcheetah.HalfCheetahEnv`, replay
buffer, SAC updates) on ``task=halfcheetah_train`` with the env's own reward
(``reward=dense``), evaluation off, one torch thread, in this process. The rate
of a variant is the median of its logged per-window rates
(``time/window_env_steps_per_s``) over the windows that start at or after
``learning_starts`` (updates included). Variants run in turn, the whole list
``--rounds`` times; the table gives each variant's median over rounds and its
ratio to ``sac_cpu`` (per round, then the median), and what 1M env steps would
take at that rate.

- ``sac_cpu``: ``algo=sac_cpu`` (128 envs, 1 update per 16 env steps, 2x128, batch 256);
- ``sac_cpu_utd0.25``: the same with 4x the updates (1 per 4 env steps);
- ``sac_small``: ``algo=sac`` (16 envs, UTD 0.5: 32 updates per 64 steps) with
  2x128 networks and batch 256;
- ``sac``: ``algo=sac``, the paper's configuration (3x256, batch 1024, UTD 0.5);
- ``drs_learn_sac_cpu``: ``sac_cpu`` learning a DrS reward (``reward=drs``): stage
  routing and a discriminator step per update. Its one head needs success states
  from the start, and no HalfCheetah policy reaches a return of 4800 here, so the
  success buffer gets stand-in states (random-policy observations saved as
  ``demos``): they make the discriminator work as in a real run; they are not demos.

    OMP_NUM_THREADS=1 python benchmarks/bench_halfcheetah_sac.py            # ~6 min
    OMP_NUM_THREADS=1 python benchmarks/bench_halfcheetah_sac.py --only sac_cpu,sac_small
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch
from _timing import OtherLoad

#: name -> (overrides, learning_starts, env steps after learning starts)
VARIANTS: dict[str, tuple[list[str], int, int]] = {
    "sac_cpu": (["algo=sac_cpu"], 4096, 3 * 8192),
    "sac_cpu_utd0.25": (["algo=sac_cpu", "algo.utd=0.25"], 4096, 3 * 4096),
    "sac_small": (
        ["algo=sac", "algo.agent.hidden=128", "algo.agent.depth=2", "algo.replay.batch_size=256"],
        4096,
        3 * 1024,
    ),
    "sac": (["algo=sac"], 4096, 3 * 256),
    "drs_learn_sac_cpu": (["algo=sac_cpu", "reward=drs"], 4096, 3 * 8192),
}


def _stand_in_demos(path: Path) -> None:
    from torchrl_drs.envs.locomotion.halfcheetah import HalfCheetahEnv

    roll = HalfCheetahEnv(4, max_steps=100, seed=1).rollout(100)
    torch.save({"next": {"observation": roll["next", "observation"].reshape(-1, 17)}}, path)


def run_variant(name: str, tmp: Path) -> float:
    from hydra import compose, initialize_config_module

    from torchrl_drs.trainer import train

    overrides, starts, after = VARIANTS[name]
    window = after // 3
    extra = [
        "task=halfcheetah_train",
        "reward=dense",
        *overrides,
        f"algo.collector.learning_starts={starts}",
        f"total_steps={starts + after}",
        f"log_every={window}",
        "eval.episodes=0",
        "checkpoint.every=10000000",
        "progress=false",
    ]
    if "reward=drs" in overrides:
        demos = tmp / "stand_in_demos.pt"
        if not demos.is_file():
            _stand_in_demos(demos)
        extra.append(f"demos={demos}")
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose("learn", overrides=extra)
    run_dir = Path(tempfile.mkdtemp(dir=tmp))
    with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink):
        train(cfg, run_dir)
    with (run_dir / "metrics.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("time/window_env_steps_per_s")]
    # a window ending at step s began at s - window: keep those that began after learning starts
    rates = [
        float(r["time/window_env_steps_per_s"]) for r in rows if int(r["step"]) - window >= starts
    ]
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--only", default="", help="comma-separated variant names")
    args = parser.parse_args()
    torch.set_num_threads(1)
    names = [n for n in VARIANTS if not args.only or n in args.only.split(",")]
    if "sac_cpu" not in names:
        names.insert(0, "sac_cpu")
    print(
        f"SAC loop on halfcheetah_train, {args.rounds} rounds; os.cpu_count()={os.cpu_count()}, "
        f"torch threads={torch.get_num_threads()}"
    )
    rates: dict[str, list[float]] = {n: [] for n in names}
    load = OtherLoad()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.rounds):
            for name in names:
                rates[name].append(run_variant(name, Path(tmp)))
    other = load.cores()
    print(f"{'variant':<20} {'env steps/s':>12} {'x sac_cpu':>10} {'1M steps':>10}")
    for name in names:
        med = statistics.median(rates[name])
        ratio = statistics.median(r / b for r, b in zip(rates[name], rates["sac_cpu"], strict=True))
        print(f"{name:<20} {med:>12.0f} {ratio:>10.2f} {1e6 / med / 3600:>9.1f}h")
    print(
        f"other jobs' load while timing: {other:.2f} cores; {time.perf_counter() - t0:.0f} s in all"
    )


if __name__ == "__main__":
    main()
