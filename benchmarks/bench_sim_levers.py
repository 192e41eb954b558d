"""What a simulator-bound CPU loop learns per CPU-second, one SAC lever at a time (issue 17).

Each variant is a real run (``torchrl_drs.trainer.train``, ``phase=reuse``,
``reward=dense``: ManiSkill's own normalised dense reward, so the question is the
loop's, not the learned reward's) on a ManiSkill task (default the pick-and-place
family's training objects), started from ``algo=sac_sim`` with one lever changed:
UTD (1/16 .. 1), network width / depth, batch, number of envs. Each run gets the same
budget of its own process CPU time (``--cpu-minutes``; read from ``/proc``, so other
jobs' load costs wall time, not budget); at the budget it is sent SIGTERM, which the
trainer answers with a checkpoint and a clean stop. ``--parallel`` runs go side by
side (2 on the 2-vCPU machines: load hits both alike).

Printed per variant, from its greedy evaluations (``eval.*`` every ``--eval-every``
env steps): env steps and CPU seconds reached, env steps per CPU-second, and the
evaluation curve against both (success, reach of the first stage, the env's return).
Also written to ``<out>/levers.md`` and ``levers.csv``. A table that shows no success
anywhere says the budget is too small for the task, not that the levers are equal:
compare the first-stage reach and the return.

    OMP_NUM_THREADS=1 python benchmarks/bench_sim_levers.py --variants "sac_sim,UTD 1/16" --cpu-minutes 2
    OMP_NUM_THREADS=1 python benchmarks/bench_sim_levers.py   # all 8, 30 CPU-minutes each: ~2 h on 2 cores
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

#: name -> overrides on top of algo=sac_sim
VARIANTS: dict[str, list[str]] = {
    "sac_sim": [],
    "UTD 1/16": ["algo.utd=0.0625"],
    "UTD 1/2": ["algo.utd=0.5"],
    "UTD 1": ["algo.utd=1.0"],
    "2x128 nets": ["algo.agent.hidden=128"],
    "3x256 nets": ["algo.agent.depth=3"],
    "batch 512": ["algo.replay.batch_size=512"],
    "16 envs": ["algo.collector.num_envs=16", "algo.collector.train_every=16"],
}

_CHILD = """
import sys, json, torch
torch.set_num_threads(1)
from hydra import compose, initialize_config_module
from torchrl_drs.trainer import train
overrides, run_dir = json.loads(sys.argv[1]), sys.argv[2]
with initialize_config_module("torchrl_drs.conf", version_base=None):
    cfg = compose("reuse", overrides=overrides)
train(cfg, run_dir)
"""


def cpu_seconds(pid: int) -> float:
    """utime + stime of a live process (``/proc/<pid>/stat``), in seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def eval_rows(run_dir: Path) -> list[dict[str, str]]:
    path = run_dir / "metrics.csv"
    if not path.exists():
        return []
    with path.open() as f:
        return [r for r in csv.DictReader(f) if r.get("eval/success_rate")]


def _overrides(args: argparse.Namespace, name: str) -> list[str]:
    return [
        f"task={args.task}",
        "reward=dense",
        "algo=sac_sim",
        *VARIANTS[name],
        f"seed={args.seed}",
        "total_steps=100000000",  # the CPU budget ends the run (SIGTERM)
        # the replay buffer is preallocated (total_steps rows when null) and each
        # checkpoint saves it whole: 100M rows filled 67 GB of disk in a first try
        f"algo.replay.buffer_size={args.buffer_size}",
        f"eval.every={args.eval_every}",
        f"eval.episodes={args.eval_episodes}",
        "eval.num_envs=8",
        f"log_every={args.eval_every}",
        f"checkpoint.every={args.eval_every * 10}",
        "progress=false",
    ]


def run_variants(args: argparse.Namespace, names: list[str]) -> dict[str, list[dict[str, float]]]:
    """Runs the variants, ``args.parallel`` at a time; returns each one's evaluation curve."""
    budget = args.cpu_minutes * 60
    pending, live, curves = list(names), {}, {n: [] for n in names}
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    while pending or live:
        while pending and len(live) < args.parallel:
            name = pending.pop(0)
            run_dir = args.out / name.replace(" ", "_").replace("/", "-")
            log = (args.out / f"{run_dir.name}.log").open("w")
            proc = subprocess.Popen(
                [sys.executable, "-c", _CHILD, json.dumps(_overrides(args, name)), str(run_dir)],
                env=env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
            live[name] = (proc, run_dir, time.perf_counter(), log, False)
            print(f"[levers] {name}: started ({run_dir})", flush=True)
        time.sleep(1.0)
        for name, (proc, run_dir, t0, log, stopping) in list(live.items()):
            if proc.poll() is not None:
                log.close()
                del live[name]
                print(f"[levers] {name}: finished, rc {proc.returncode}", flush=True)
                if proc.returncode not in (0, -signal.SIGTERM):
                    print(f"[levers] {name}: see {args.out / (run_dir.name + '.log')}")
                continue
            try:
                cpu = cpu_seconds(proc.pid)
            except (FileNotFoundError, ProcessLookupError):
                continue
            rows = eval_rows(run_dir)
            for row in rows[len(curves[name]) :]:  # new evaluations: stamp them now
                curves[name].append(
                    {
                        "step": float(row["step"]),
                        "cpu_s": cpu,
                        "wall_s": time.perf_counter() - t0,
                        "success": float(row["eval/success_rate"]),
                        "reach1": float(row.get(f"eval/reach_{args.first_stage}") or "nan"),
                        "return": float(row.get("eval/return") or "nan"),
                    }
                )
            if cpu >= budget and not stopping:
                proc.send_signal(signal.SIGTERM)  # the trainer checkpoints and stops
                live[name] = (proc, run_dir, t0, log, True)
                print(f"[levers] {name}: {cpu:.0f} CPU-s reached, stopping", flush=True)
    return curves


def table(curves: dict[str, list[dict[str, float]]]) -> list[str]:
    lines = [
        "| variant | env steps | CPU-s | env steps / CPU-s | best success | best reach (stage 1) "
        "| last return | curve: step (CPU-s) success / reach / return |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, rows in curves.items():
        if not rows:
            lines.append(f"| {name} | - | - | - | no evaluation | | | |")
            continue
        last = rows[-1]
        curve = "; ".join(
            f"{r['step']:.0f} ({r['cpu_s']:.0f}) {r['success']:.2f}/{r['reach1']:.2f}/{r['return']:.1f}"
            for r in rows
        )
        lines.append(
            f"| {name} | {last['step']:.0f} | {last['cpu_s']:.0f} | "
            f"{last['step'] / max(last['cpu_s'], 1e-9):.0f} | "
            f"{max(r['success'] for r in rows):.2f} | {max(r['reach1'] for r in rows):.2f} | "
            f"{last['return']:.1f} | {curve} |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pick_place_train")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma separated")
    parser.add_argument("--cpu-minutes", type=float, default=30.0, help="per variant")
    parser.add_argument("--eval-every", type=int, default=20_000)
    parser.add_argument("--eval-episodes", type=int, default=16)
    parser.add_argument("--parallel", type=int, default=2)
    parser.add_argument("--buffer-size", type=int, default=500_000, help="replay rows")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("outputs/bench_sim_levers"))
    args = parser.parse_args()
    names = [n.strip() for n in args.variants.split(",") if n.strip()]
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        parser.error(f"--variants: unknown {unknown}; known: {list(VARIANTS)}")
    args.out.mkdir(parents=True, exist_ok=True)
    from hydra import compose, initialize_config_module

    from torchrl_drs.builders import stage_names

    with initialize_config_module("torchrl_drs.conf", version_base=None):
        args.first_stage = stage_names(compose("reuse", overrides=[f"task={args.task}"]))[0]
    print(
        f"[levers] {args.task}, reward=dense, {len(names)} variants x {args.cpu_minutes} "
        f"CPU-min, {args.parallel} side by side, os.cpu_count()={os.cpu_count()}"
    )
    t0 = time.perf_counter()
    curves = run_variants(args, names)
    lines = table(curves)
    (args.out / "levers.md").write_text("\n".join(lines) + "\n")
    with (args.out / "levers.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["variant", "step", "cpu_s", "wall_s", "success", "reach1", "return"])
        for name, rows in curves.items():
            for r in rows:
                w.writerow(
                    [
                        name,
                        *(r[k] for k in ("step", "cpu_s", "wall_s", "success", "reach1", "return")),
                    ]
                )
    print("\n".join(lines))
    print(f"[levers] wrote {args.out / 'levers.md'} in {(time.perf_counter() - t0) / 60:.1f} min")


if __name__ == "__main__":
    main()
