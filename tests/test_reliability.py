"""Run reliability through the real trainer: one process per run directory, verified resumes,
reuse that checks the whole artifact, and the notes a run prints."""

from __future__ import annotations

import csv
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module
from tiny_point import TINY

from torchrl_drs import load_reward, save_reward
from torchrl_drs.config import ConfigError
from torchrl_drs.rundir import MANIFEST, RunDirLockedError
from torchrl_drs.trainer import train


def _cfg(phase: str, *overrides: str):
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return compose(phase, overrides=[*TINY, *overrides])


def _steps(run: Path) -> list[int]:
    with (run / "metrics.csv").open() as f:
        return [int(float(r["step"])) for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def learned(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("learn")
    train(_cfg("learn", "total_steps=2048", "checkpoint.every=512"), run)
    return run


def test_every_checkpoint_has_a_manifest_and_metrics_show_saturation(learned):
    ckpts = sorted((learned / "checkpoints").glob("checkpoint-*"))
    assert ckpts and all((c / MANIFEST).is_file() for c in ckpts)
    with (learned / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert any(r.get("disc/saturated_head0") not in (None, "") for r in rows)


def test_resume_skips_a_truncated_checkpoint_and_uses_the_previous(learned, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(learned, run)
    newest, previous = sorted((run / "checkpoints").glob("checkpoint-*"))[-1:-3:-1]
    memmap = max(newest.rglob("*.memmap"), key=lambda p: p.stat().st_size)
    with memmap.open("r+b") as f:  # truncate -s 100
        f.truncate(100)
    proc = subprocess.run(
        [
            str(Path(sys.executable).parent / "drs-learn"),
            *TINY,
            "total_steps=3072",
            "checkpoint.every=512",
            "resume=true",
            f"hydra.run.dir={run}",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout + proc.stderr
    assert f"{newest.name} is damaged or incomplete, skipped" in out and memmap.name in out
    assert f"resumed from {previous}" in out
    steps = _steps(run)
    assert steps == sorted(set(steps)) and steps[-1] == 3072  # nothing twice, none out of order


def test_a_stopped_learning_run_gives_its_reward_from_its_checkpoint(learned, tmp_path):
    """``resume=true`` with ``total_steps`` at or below the checkpoint's step trains no
    further and writes ``reward.pt`` from it (README, "Kill and resume")."""
    import shutil

    run = tmp_path / "run"
    shutil.copytree(learned, run)
    (run / "reward.pt").unlink()
    newest = sorted((run / "checkpoints").glob("checkpoint-*"))[-1]
    shutil.rmtree(newest)  # as if stopped after the previous checkpoint
    before = _steps(run)
    train(_cfg("learn", "total_steps=1024", "checkpoint.every=512", "resume=true"), run)
    _, meta = load_reward(run / "reward.pt")
    assert meta["steps"] == 1536 < 2048
    assert _steps(run) == [s for s in before if s <= 1536]  # no step trained past it


def test_resume_with_no_intact_checkpoint_is_a_clear_error(learned, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(learned, run)
    for ckpt in (run / "checkpoints").glob("checkpoint-*"):
        (ckpt / MANIFEST).unlink()
    with pytest.raises(RuntimeError, match="no intact checkpoint"):
        train(_cfg("learn", "total_steps=3072", "checkpoint.every=512", "resume=true"), run)


def test_a_second_process_cannot_write_a_run_directory_in_use(tmp_path):
    code = (
        "import time; from torchrl_drs.rundir import RunDirLock\n"
        f"RunDirLock({str(tmp_path)!r}).acquire(); print('held', flush=True); time.sleep(60)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RunDirLockedError, match=f"process {holder.pid}"):
            train(_cfg("learn", "total_steps=512", "checkpoint.every=512"), tmp_path)
        assert not (tmp_path / "metrics.csv").exists()  # refused before writing anything
    finally:
        holder.kill()
        holder.wait()


def test_reuse_refuses_a_formulation_mismatch_unless_allowed(learned, tmp_path):
    artifact = str(learned / "reward.pt")
    with pytest.raises(ConfigError, match="reward.formulation.*'drs', the formulation"):
        train(
            _cfg(
                "reuse",
                "reward=sum_tanh",
                f"reward.checkpoint={artifact}",
                "total_steps=256",
                "checkpoint.every=256",
            ),
            tmp_path / "a",
        )
    train(
        _cfg(
            "reuse",
            "reward=sum_tanh",
            f"reward.checkpoint={artifact}",
            "total_steps=256",
            "checkpoint.every=256",
            "reward.allow_formulation_mismatch=true",
        ),
        tmp_path / "b",
    )


def test_reuse_keeps_untrained_heads_off_and_says_so(learned, tmp_path, capsys):
    disc, meta = load_reward(learned / "reward.pt")
    disc.trained.copy_(torch.tensor([True, True, False]))  # as if no data reached head 2
    path = save_reward(
        tmp_path / "r.pt",
        disc,
        indicator_names=meta["indicator_names"],
        task_family=meta["task_family"],
        formulation="drs",
    )
    train(
        _cfg(
            "reuse",
            "reward=drs",
            f"reward.checkpoint={path}",
            "total_steps=256",
            "checkpoint.every=256",
        ),
        tmp_path / "run",
    )
    assert "head(s) [2] of this reward never trained" in capsys.readouterr().err


def test_a_gpu_sized_algo_on_the_cpu_says_what_it_is_in_for(tmp_path, capsys):
    sac = [o.replace("algo=sac_cpu", "algo=sac") for o in TINY]
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose("learn", overrides=[*sac, "total_steps=1024", "checkpoint.every=1024"])
    train(cfg, tmp_path)
    err = capsys.readouterr().err
    assert "algo=sac is sized for a GPU" in err and "env steps/s" in err and "algo=sac_cpu" in err
    # judged once, on a window that began after learning_starts=256 (updates included)
    assert err.count("sized for a GPU") == 1
    start = int(re.search(r"env steps (\d+)-\d+ \(updates included\)", err).group(1))
    assert start >= 256
    train(_cfg("learn", "total_steps=512", "checkpoint.every=512"), tmp_path / "b")
    assert "sized for a GPU" not in capsys.readouterr().err


def test_stage_buffers_are_sized_from_the_budget():
    from torchrl_drs.builders import stage_buffer_capacity

    assert stage_buffer_capacity(_cfg("learn", "total_steps=2048")) == 2048 + 200_000
    assert stage_buffer_capacity(_cfg("learn", "total_steps=6000000")) == 2_000_000
    assert stage_buffer_capacity(_cfg("learn", "reward.disc.capacity=77")) == 77


@pytest.mark.slow
def test_fault_injection_kills_damage_and_resumes(tmp_path):
    script = Path(__file__).resolve().parents[1] / "scripts" / "fault_injection.py"
    proc = subprocess.run(
        [
            sys.executable,
            str(script),
            "--kills",
            "6",
            "--total-steps",
            "16384",
            "--every",
            "2048",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert "all checks passed" in proc.stdout
    assert "| checkpoints damaged / detected and skipped | 2 / 2 |" in proc.stdout


def test_a_checkpoint_that_would_not_fit_on_the_disk_stops_the_run_with_the_sizes(
    tmp_path, monkeypatch
):
    """On a full disk a memory-mapped write kills the process silently (SIGBUS): check first."""
    import shutil

    import torchrl_drs.rundir as rundir
    from torchrl_drs.rundir import find_intact_checkpoint

    real, calls = shutil.disk_usage, []

    def disk_usage(path):  # the disk fills up after the first checkpoint
        calls.append(path)
        usage = real(path)
        return usage if len(calls) == 1 else usage._replace(free=1 << 20)

    monkeypatch.setattr(rundir.shutil, "disk_usage", disk_usage)
    # total_steps=10**6: a replay buffer preallocated for a million rows, saved whole
    cfg = _cfg("learn", "total_steps=1000000", "checkpoint.every=512")
    with pytest.raises(OSError, match=r"checkpoint at step 1024 needs about 0\.\d+ GB") as err:
        train(cfg, tmp_path / "run")
    assert "algo.replay.buffer_size" in str(err.value) and "GB is free" in str(err.value)
    assert find_intact_checkpoint(tmp_path / "run" / "checkpoints").name.endswith("512")
