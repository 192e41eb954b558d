"""Run-directory integrity: the lock between processes, checkpoint manifests and their checks."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_drs.rundir import (
    MANIFEST,
    RunDirLock,
    RunDirLockedError,
    find_intact_checkpoint,
    verify_checkpoint,
    write_manifest,
)


def _holder(run_dir: Path) -> subprocess.Popen:
    code = (
        "import sys, time; from torchrl_drs.rundir import RunDirLock\n"
        f"lock = RunDirLock({str(run_dir)!r}).acquire(); print('held', flush=True); time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_process_is_refused_with_the_holders_pid_and_a_kill_frees_it(tmp_path):
    proc = _holder(tmp_path)
    try:
        with pytest.raises(RunDirLockedError, match=f"in use by process {proc.pid}"):
            RunDirLock(tmp_path).acquire()
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    with RunDirLock(tmp_path):  # the OS released it: no stale lock after SIGKILL
        assert (tmp_path / ".lock").read_text().strip() == str(os.getpid())


def _checkpoint(root: Path, step: int, payload: bytes = b"0123456789" * 100) -> Path:
    path = root / f"checkpoint-{step:012d}"
    (path / "replay_buffer" / "storage").mkdir(parents=True)
    (path / "replay_buffer" / "storage" / "observation.memmap").write_bytes(payload)
    (path / "agent.pt").write_bytes(b"agent")
    write_manifest(path)
    return path


def test_truncated_bitflipped_and_missing_files_are_all_detected(tmp_path):
    ckpt = _checkpoint(tmp_path, 10)
    memmap = ckpt / "replay_buffer" / "storage" / "observation.memmap"
    assert verify_checkpoint(ckpt) == []
    with memmap.open("r+b") as f:  # truncate -s 100
        f.truncate(100)
    assert "1000" in verify_checkpoint(ckpt)[0] and "100 bytes" in verify_checkpoint(ckpt)[0]
    memmap.write_bytes(b"0123456789" * 99 + b"0123456788")  # one bit flipped, same size
    assert "CRC-32" in verify_checkpoint(ckpt)[0]
    memmap.unlink()
    assert verify_checkpoint(ckpt) == ["replay_buffer/storage/observation.memmap: missing"]
    (ckpt / MANIFEST).unlink()  # killed between publication and manifest
    assert "not known to be complete" in verify_checkpoint(ckpt)[0]


def test_the_newest_intact_checkpoint_is_chosen_and_none_intact_is_an_error(tmp_path):
    assert find_intact_checkpoint(tmp_path) is None
    old, new = _checkpoint(tmp_path, 10), _checkpoint(tmp_path, 20)
    assert find_intact_checkpoint(tmp_path) == new
    (new / "agent.pt").write_bytes(b"")
    with pytest.warns(RuntimeWarning, match=r"checkpoint-000000000020.*agent.pt: 0 bytes"):
        assert find_intact_checkpoint(tmp_path) == old
    (old / "agent.pt").write_bytes(b"agenT")
    with pytest.warns(RuntimeWarning), pytest.raises(RuntimeError, match="no intact checkpoint"):
        find_intact_checkpoint(tmp_path)


def test_manifest_write_is_atomic(tmp_path):
    ckpt = _checkpoint(tmp_path, 10)
    before = (ckpt / MANIFEST).read_text()
    write_manifest(ckpt)
    assert (ckpt / MANIFEST).read_text() == before
    assert not list(ckpt.glob("*.tmp"))


def test_the_new_manifest_is_written_before_older_checkpoints_are_pruned(tmp_path, monkeypatch):
    from torchrl.checkpoint import Checkpoint

    import torchrl_drs.builders as builders

    rotation = builders._ManifestRotation(tmp_path, keep_last=1)
    rotation.save(Checkpoint(value={"step": 1}), step=1)
    first = sorted(tmp_path.glob("checkpoint-*"))
    assert len(first) == 1 and verify_checkpoint(first[0]) == []

    def killed(path):  # a kill while the next manifest is written
        raise KeyboardInterrupt

    monkeypatch.setattr(builders, "write_manifest", killed)
    with pytest.raises(KeyboardInterrupt):
        rotation.save(Checkpoint(value={"step": 2}), step=2)
    assert find_intact_checkpoint(tmp_path) == first[0]  # the old one was not pruned
    monkeypatch.undo()
    rotation.save(Checkpoint(value={"step": 3}), step=3)  # unrecorded step 2 is not kept
    assert [p.name[-3:] for p in sorted(tmp_path.glob("checkpoint-*"))] == ["003"]
