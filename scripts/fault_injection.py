"""Fault injection: SIGKILL a learning run at random moments, damage checkpoints, resume; check it.

A short DrS learning run on the point pick-and-place family is started with a small
checkpoint interval, killed with SIGKILL ``--kills`` times at random moments (some
while a checkpoint is being written: the kill is timed right after a checkpoint
folder appears), and resumed each time with ``resume=true``. Before some resumes the
newest checkpoint is damaged on purpose (truncated, one bit flipped, a file
deleted). At the end it checks:

- every resume started from the newest intact checkpoint (damaged ones skipped,
  with the warning naming them);
- no env step appears twice in ``metrics.csv`` and the steps only increase;
- env steps lost per kill <= one checkpoint interval (+ one collector batch);
- the run finished at ``total_steps`` and wrote its reward artifact.

It prints the figures as a table (kills survived, checkpoints damaged and
detected, env steps lost per kill) and exits non-zero if a check fails.

    .venv/bin/python scripts/fault_injection.py --kills 6 --seed 0   # about 3 minutes on 2 cores
"""

from __future__ import annotations

import argparse
import csv
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
RESUMED = re.compile(r"resumed from (\S+) at env step (\d+)")


def _run_args(run_dir: Path, total: int, every: int, demos: Path) -> list[str]:
    return [
        str(BIN / "drs-learn"),
        "task=point_pick_place_train",
        "algo=sac_cpu",
        f"total_steps={total}",
        f"checkpoint.every={every}",
        "checkpoint.keep_last=3",
        f"log_every={every // 2}",
        "eval.episodes=0",
        f"demos={demos}",
        "progress=false",
        f"hydra.run.dir={run_dir}",
    ]


def _checkpoints(run_dir: Path) -> list[Path]:
    folder = run_dir / "checkpoints"
    return sorted(folder.glob("checkpoint-*")) if folder.is_dir() else []


def _step_of(path: Path) -> int:
    return int(path.name.split("-")[-1])


def _damage(ckpt: Path, how: str, rng: random.Random) -> str:
    files = sorted(p for p in ckpt.rglob("*.memmap") if p.stat().st_size > 16)
    target = rng.choice(files)
    if how == "truncate":
        with target.open("r+b") as f:
            f.truncate(max(1, target.stat().st_size // 3))
    elif how == "bitflip":
        with target.open("r+b") as f:
            f.seek(target.stat().st_size // 2)
            byte = f.read(1)
            f.seek(-1, os.SEEK_CUR)
            f.write(bytes([byte[0] ^ 0x01]))
    else:
        target.unlink()
    return f"{how} {target.relative_to(ckpt)}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=6)
    parser.add_argument("--total-steps", type=int, default=40_960)
    parser.add_argument("--every", type=int, default=4096, help="checkpoint interval")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=REPO / "outputs" / "fault_injection")
    args = parser.parse_args()
    rng = random.Random(args.seed)
    run_dir = args.out / time.strftime("%Y-%m-%d_%H-%M-%S")
    run_dir.mkdir(parents=True)
    demos = run_dir.parent / "demos.pt"
    subprocess.run(
        [str(BIN / "drs-demos"), "point_pick_place", "--num", "20", "--out", str(demos)],
        check=True,
        capture_output=True,
    )
    cmd = _run_args(run_dir, args.total_steps, args.every, demos)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    failures: list[str] = []
    kills, damaged, lost, detected = 0, [], [], 0
    expected_resume: int | None = None  # the step the next resume must start from
    just_damaged: str | None = None  # the checkpoint the next resume must skip
    for attempt in range(args.kills + 1):
        # what this attempt's resume must do, from how the previous attempt ended
        want_resume, want_skipped = expected_resume, just_damaged
        log = (run_dir / f"attempt{attempt}.log").open("w")
        proc = subprocess.Popen(
            [*cmd, *(["resume=true"] if attempt else [])],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=run_dir,
        )
        if attempt < args.kills:
            before = {p.name for p in _checkpoints(run_dir)}
            # a kill between a checkpoint's publication and its manifest leaves it
            # unrecorded; with no earlier intact one that is (rightly) an error to resume
            during_write = attempt % 2 == 1 and any(
                (run_dir / "checkpoints" / name / "drs_manifest.json").is_file() for name in before
            )
            deadline = time.time() + 600
            while proc.poll() is None and time.time() < deadline:
                new = [p for p in _checkpoints(run_dir) if p.name not in before]
                if during_write and new:
                    break  # a checkpoint folder just appeared: kill while it is being finished
                if not during_write and new and rng.random() < 0.3:
                    time.sleep(rng.uniform(0.0, 2.0))
                    break
                time.sleep(0.02)
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGKILL)
                kills += 1
            proc.wait()
            log.close()
            rows = _read_steps(run_dir)
            reached = rows[-1] if rows else 0
            intact = [p for p in _checkpoints(run_dir) if (p / "drs_manifest.json").is_file()]
            expected_resume = _step_of(intact[-1]) if intact else None
            just_damaged = None
            if len(intact) > 1 and attempt % 3 == 2:  # damage the newest: resume must skip it
                how = ("truncate", "bitflip", "delete")[len(damaged) % 3]
                damaged.append((intact[-1].name, _damage(intact[-1], how, rng)))
                just_damaged = intact[-1].name
                expected_resume = _step_of(intact[-2])
            if expected_resume is not None and just_damaged is None:
                lost.append(reached - expected_resume)  # (a damaged checkpoint costs one more)
        else:
            proc.wait()
            log.close()
        text = (run_dir / f"attempt{attempt}.log").read_text()
        if attempt:
            match = RESUMED.search(text)
            got = int(match.group(2)) if match else None
            if got != want_resume:
                failures.append(
                    f"attempt {attempt}: resumed at {got}, expected {want_resume}\n{text[-800:]}"
                )
            if want_skipped and re.search(rf"{want_skipped} is damaged.*skipped", text):
                detected += 1
            elif want_skipped:
                failures.append(f"attempt {attempt}: damaged {want_skipped} not reported")
    final_text = (run_dir / f"attempt{args.kills}.log").read_text()
    if "reward artifact" not in final_text or f"done: {args.total_steps}" not in final_text:
        failures.append(f"the final attempt did not finish:\n{final_text[-1500:]}")
    steps = _read_steps(run_dir)
    if len(steps) != len(set(steps)) or steps != sorted(steps):
        failures.append(f"metrics.csv steps repeat or go back: {steps}")
    batch = 128  # sac_cpu's collector batch
    worst = max(lost, default=0)
    if worst > args.every + batch:
        failures.append(f"a kill lost {worst} env steps > one interval ({args.every}) + a batch")
    print("| figure | value |\n|---|---|")
    print(f"| kills survived (SIGKILL, half timed at a checkpoint write) | {kills} |")
    print(f"| checkpoints damaged / detected and skipped | {len(damaged)} / {detected} |")
    print(f"| env steps lost per kill (max, interval {args.every}) | {worst} |")
    print(f"| metrics.csv rows, duplicated steps | {len(steps)}, {len(steps) - len(set(steps))} |")
    for name, what in damaged:
        print(f"  damaged {name}: {what}")
    for failure in failures:
        print("FAIL:", failure)
    print("fault injection:", "FAILED" if failures else "all checks passed", f"({run_dir})")
    return 1 if failures else 0


def _read_steps(run_dir: Path) -> list[int]:
    path = run_dir / "metrics.csv"
    if not path.is_file():
        return []
    with path.open() as f:
        return [int(float(r["step"])) for r in csv.DictReader(f)]


if __name__ == "__main__":
    sys.exit(main())
