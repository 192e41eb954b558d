"""Peak resident memory of a run at the paper's budgets: learning 2M env steps, reuse 6M, pick-and-place.

Each budget runs ``torchrl_drs.trainer.train`` in a fresh Python process on the real
pick-and-place task (ManiSkill3 ``PickSingleYCB`` on the CPU, state observations:
47 values with the two stage indicators, 4 actions), with the paper's agent
(``algo=sac``: 16 envs, 3x256 networks, batch 1024, UTD 0.5) and the storages sized
for the budget:

- ``learn``: ``task=pick_place_train reward=drs phase=learn``, replay buffer of
  2,000,000 rows (``algo.replay.buffer_size``), stage buffers of 2,000,000 rows each
  (``reward.disc.capacity``: what ``stage_buffer_capacity`` gives a 2M-step run),
  ``--demo-states`` synthetic success demos in ``B_K``, discriminator batch 1024;
- ``reuse``: ``task=pick_place_test reward=drs phase=reuse`` with the reward the
  learning run wrote, replay buffer of 6,000,000 rows.

Only ``--steps`` env steps actually run (updates from ``--learning-starts`` on),
then the final evaluation, checkpoint and artifact, as at the end of a real run. A
torchrl ``LazyTensorStorage`` allocates its rows with ``torch.empty``, so pages that
were never written are not resident; to measure what a run costs once its storages
are full, every storage is written in full (``zero_()``) right after torchrl
allocates it (``LazyTensorStorage._init_standard`` wrapped in the child process;
``--no-fill`` skips that and shows the lazily committed footprint instead). The
stage buffers hold at most ``total_steps`` + demo rows together, but each is
allocated (and here filled) at its full capacity once it gets its first row; a
short run allocates only the buffers that received rows (printed), so the filled
learning run is an upper bound for those.

The peak is the child's ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` (and
``VmHWM`` from ``/proc/self/status``), read as it exits. The reference
implementation states about 96 GB of RAM for its pick-and-place reuse. The last line
is exactly ``peak RSS at the paper's reuse budget: X.X GB`` (GB = 1e9 bytes; goal
<= 8 GB).

Usage (about 3-4 minutes on 2 cores, most of it ManiSkill start-up and 2x256 paper-size updates)::

    OMP_NUM_THREADS=1 python benchmarks/bench_memory.py
    OMP_NUM_THREADS=1 python benchmarks/bench_memory.py --no-fill    # storages committed lazily

This is a script, not a test: it asserts nothing about memory.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BUDGETS = {"learn": 2_000_000, "reuse": 6_000_000}


def _vm_hwm_bytes() -> float:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return float("nan")


def child(args: argparse.Namespace) -> None:
    """One run in this (fresh) process; prints one JSON line."""
    import torch
    from hydra import compose, initialize_config_module
    from torchrl.data.replay_buffers.storages import LazyTensorStorage

    from torchrl_drs.trainer import train

    storages: list[dict[str, float]] = []
    original = LazyTensorStorage._init_standard

    def init_and_fill(self, data):  # the storage as torchrl allocates it, then written in full
        original(self, data)
        if args.fill:
            self._storage.zero_()
        storages.append({"rows": float(self.max_size), "bytes": float(self._storage.bytes())})

    LazyTensorStorage._init_standard = init_and_fill
    budget = BUDGETS[args.child]
    common = [
        "algo=sac",
        f"seed={args.seed}",
        f"total_steps={args.steps}",
        f"algo.replay.buffer_size={budget}",
        f"algo.collector.learning_starts={args.learning_starts}",
        f"log_every={args.steps}",
        "eval.every=0",  # the final evaluation only
        f"checkpoint.every={10 * args.steps}",  # the final checkpoint only
        "progress=false",
        "threads=1",
    ]
    if args.child == "learn":
        overrides = [
            "task=pick_place_train",
            "reward=drs",
            f"reward.disc.capacity={budget}",
            f"demos={args.demos}",
            *common,
        ]
        name = "learn"
    else:
        overrides = [
            "task=pick_place_test",
            "reward=drs",
            f"reward.checkpoint={args.reward}",
            *common,
        ]
        name = "reuse"
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(name, overrides=overrides)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    train(cfg, args.run_dir)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0  # KiB on Linux
    print(
        json.dumps(
            {
                "peak_rss": peak,
                "vm_hwm": _vm_hwm_bytes(),
                "storages": storages,
                "wall_s": time.perf_counter() - t0,
            }
        )
    )


def run_child(args: argparse.Namespace, budget: str, run_dir: Path, **extra: str) -> dict:
    cmd = [
        sys.executable,
        __file__,
        "--child",
        budget,
        "--run-dir",
        str(run_dir),
        "--steps",
        str(args.steps),
        "--learning-starts",
        str(args.learning_starts),
        "--seed",
        str(args.seed),
        *(["--no-fill"] if not args.fill else []),
    ]
    for key, value in extra.items():
        cmd += [f"--{key}", value]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=os.environ.copy())
    if proc.returncode != 0:
        sys.stderr.write(proc.stdout[-3000:] + proc.stderr[-3000:])
        raise SystemExit(f"the {budget} run failed (exit {proc.returncode})")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["process_s"] = time.perf_counter() - t0
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=2048, help="env steps actually run")
    parser.add_argument("--learning-starts", type=int, default=1536)
    parser.add_argument("--demo-states", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-fill", dest="fill", action="store_false")
    parser.add_argument("--child", choices=sorted(BUDGETS), help=argparse.SUPPRESS)
    parser.add_argument("--run-dir", help=argparse.SUPPRESS)
    parser.add_argument("--demos", help=argparse.SUPPRESS)
    parser.add_argument("--reward", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args)
        return

    import torch
    from _timing import OtherLoad
    from bench_drs_overhead import write_demos

    print(
        f"os.cpu_count()={os.cpu_count()}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, "
        f"torch {torch.__version__}; storages {'written in full' if args.fill else 'committed lazily'}"
    )
    load = OtherLoad()
    with tempfile.TemporaryDirectory(prefix="bench_memory_") as tmp:
        tmp_path = Path(tmp)
        demos = tmp_path / "demos.pt"
        write_demos(demos, obs_dim=47, n_indicators=2, n=args.demo_states, seed=args.seed)
        results = {
            "learn": run_child(args, "learn", tmp_path / "learn", demos=str(demos)),
        }
        reward = tmp_path / "learn" / "reward.pt"
        results["reuse"] = run_child(args, "reuse", tmp_path / "reuse", reward=str(reward))
    print(
        f"\n{args.steps} env steps run per budget (updates from {args.learning_starts}); "
        f"other jobs' load {load.cores():.2f} cores"
    )
    print(f"  {'budget':<24} {'storages (rows: GB)':<52} {'peak RSS':>10} {'VmHWM':>8} {'wall':>7}")
    for name, res in results.items():
        parts = ", ".join(
            f"{s['rows'] / 1e6:.1f}M: {s['bytes'] / 1e9:.2f}" for s in res["storages"]
        )
        label = f"{name} ({BUDGETS[name] / 1e6:.0f}M steps)"
        print(
            f"  {label:<24} {parts:<52} {res['peak_rss'] / 1e9:8.2f} GB {res['vm_hwm'] / 1e9:6.2f} GB "
            f"{res['process_s']:5.0f} s"
        )
    print(f"peak RSS at the paper's reuse budget: {results['reuse']['peak_rss'] / 1e9:.1f} GB")


if __name__ == "__main__":
    main()
