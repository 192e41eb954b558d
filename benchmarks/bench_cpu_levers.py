"""Env-steps/s of the whole DrS learning loop on the CPU, one lever at a time (issue 9).

Each variant is a real ``drs-learn`` run (``torchrl_drs.trainer.train``: collector,
SAC updates, stage buffers, discriminator steps, sample-time reward) on the fast
``point_pick_place_train`` task with 100 scripted demos, evaluation off, one torch
thread, in this process. The rate is the median of the logged per-window
rates (``time/window_env_steps_per_s``) of the windows that start at least one window
after learning starts. Variants run in turn, the
whole list ``--rounds`` times (so drift hits all alike); the table gives each
variant's best round and its ratio to ``sac_cpu`` (best vs best).

The base is ``algo=sac_cpu`` (128 envs, 1 update per 16 env steps, 2x128, batch 256);
each other row changes one lever back towards the paper's configuration, or adds
bf16 autocast; ``paper`` is ``algo=sac`` (16 envs, UTD 0.5, 3x256, batch 1024,
discriminator batch 1024). ``torch.compile`` is measured per update in
``bench_sac_update.py`` (slower than eager there), not here.

    OMP_NUM_THREADS=1 python benchmarks/bench_cpu_levers.py      # about 8 minutes on 2 cores
"""

from __future__ import annotations

import argparse
import csv
import statistics
import tempfile
import time
from pathlib import Path

import torch
from _timing import OtherLoad

#: name -> (overrides, env steps to run)
VARIANTS: dict[str, tuple[list[str], int]] = {
    "sac_cpu": ([], 40_960),
    "16 envs": (["algo.collector.num_envs=16", "algo.collector.train_every=16"], 20_480),
    "UTD 0.5": (["algo.utd=0.5"], 10_240),
    "3x256 nets": (["algo.agent.hidden=256", "algo.agent.depth=3"], 20_480),
    "batch 1024": (["algo.replay.batch_size=1024", "reward.disc.batch_size=1024"], 20_480),
    "bf16 autocast": (["algo.agent.autocast=bf16"], 40_960),
    "paper (algo=sac)": (["algo=sac", "reward.disc.batch_size=1024"], 4_096),
}


def run(overrides: list[str], steps: int, demos: Path, out: Path) -> float:
    from hydra import compose, initialize_config_module

    from torchrl_drs.trainer import train

    algo = [o for o in overrides if o.startswith("algo=")] or ["algo=sac_cpu"]
    rest = [o for o in overrides if not o.startswith("algo=")]
    window = max(steps // 8, 256)
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(
            "learn",
            overrides=[
                "task=point_pick_place_train",
                *algo,
                "reward.disc.batch_size=256",
                f"demos={demos}",
                f"total_steps={steps}",
                "algo.collector.learning_starts=2048",
                f"log_every={window}",
                "eval.every=0",
                "eval.episodes=0",
                f"checkpoint.every={steps}",
                "progress=false",
                *rest,
            ],
        )
    train(cfg, out)
    with (out / "metrics.csv").open() as f:
        rates = [
            float(r["time/window_env_steps_per_s"])
            for r in csv.DictReader(f)
            if r.get("time/window_env_steps_per_s") and int(r["step"]) > 2048 + 2 * window
        ]
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--only", default="", help="comma-separated variant names")
    args = parser.parse_args()
    torch.set_num_threads(1)
    from torchrl_drs.envs.toy.point_pick_place import make_demos

    names = [n for n in VARIANTS if not args.only or n in args.only.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="levers-"))
    demos = tmp / "demos.pt"
    torch.save(make_demos(100).to_dict(), demos)
    best: dict[str, float] = {}
    load = OtherLoad()
    t0 = time.perf_counter()
    for r in range(args.rounds):
        for name in names:
            overrides, steps = VARIANTS[name]
            rate = run(overrides, steps, demos, tmp / f"{r}-{name.replace(' ', '_')}")
            best[name] = max(best.get(name, 0.0), rate)
            print(f"  round {r}: {name:18s} {rate:8.0f} env steps/s", flush=True)
    print(f"\nother jobs' load {load.cores():.2f} cores, {(time.perf_counter() - t0) / 60:.1f} min")
    base = best.get("sac_cpu")
    for name in names:
        ratio = f"{best[name] / base:.2f}" if base else "-"
        print(f"| {name} | {best[name]:.0f} env steps/s | {ratio} x sac_cpu |")


if __name__ == "__main__":
    main()
