"""A run directory's integrity: one process at a time, and checkpoints verified before a resume.

torchrl's :class:`~torchrl.checkpoint.RunCheckpointer` publishes each checkpoint
atomically (a staging folder renamed into place), but nothing records what it wrote:
a file truncated or corrupted afterwards (a full disk, a copy cut short, a bad
block) restores silently as zeros. :func:`write_manifest` records every file's size
and CRC-32 beside the checkpoint (atomically, right after it is published);
:func:`find_intact_checkpoint` verifies them, newest first, skipping a damaged or
unrecorded checkpoint with a warning that names the file. A checkpoint killed
between its publication and its manifest counts as unrecorded, so a resume never
trains on a state that was not fully written.

:class:`RunDirLock` is an advisory ``flock`` on ``<run dir>/.lock`` held for a
run's life: the OS releases it when the process dies (SIGKILL included), so it
never goes stale, and a second process gets a clear error naming the first's PID.

Examples:
    >>> import tempfile, pathlib
    >>> ckpt = pathlib.Path(tempfile.mkdtemp()) / "checkpoint-000000000010"
    >>> ckpt.mkdir(); _ = (ckpt / "state.pt").write_bytes(b"weights")
    >>> _ = write_manifest(ckpt)
    >>> verify_checkpoint(ckpt)
    []
    >>> _ = (ckpt / "state.pt").write_bytes(b"weightz")
    >>> verify_checkpoint(ckpt)
    ['state.pt: CRC-32 ... (manifest ...)']
"""

from __future__ import annotations

import fcntl
import json
import os
import pickle
import shutil
import warnings
import zlib
from pathlib import Path
from typing import Any

__all__ = [
    "MANIFEST",
    "RunDirLock",
    "RunDirLockedError",
    "UnsafeCheckpointError",
    "check_disk_space",
    "find_intact_checkpoint",
    "refuse_unsafe_pickles",
    "tensor_bytes",
    "verify_checkpoint",
    "write_manifest",
]

#: The manifest's file name inside a checkpoint folder.
MANIFEST = "drs_manifest.json"
_CHUNK = 1 << 20


class RunDirLockedError(RuntimeError):
    """Another live process holds the run directory.

    Examples:
        >>> import tempfile
        >>> run_dir = tempfile.mkdtemp()
        >>> with RunDirLock(run_dir):  # a run is writing run_dir
        ...     RunDirLock(run_dir).acquire()  # a second one starts there
        Traceback (most recent call last):
        ...
        torchrl_drs.rundir.RunDirLockedError: run directory ... is in use by process ... Two processes must not write one run. ...
    """


class UnsafeCheckpointError(pickle.UnpicklingError):
    """A checkpoint's pickle would import code when torchrl restores it.

    Examples:
        >>> import os, pickle, tempfile, pathlib
        >>> ckpt = pathlib.Path(tempfile.mkdtemp()) / "checkpoint-000000000010"
        >>> (ckpt / "replay_buffer").mkdir(parents=True)
        >>> _ = (ckpt / "replay_buffer" / "prefetch.pkl").write_bytes(pickle.dumps(os.system))
        >>> refuse_unsafe_pickles(ckpt)  # a run directory copied from someone else
        Traceback (most recent call last):
        ...
        torchrl_drs.rundir.UnsafeCheckpointError: .../replay_buffer/prefetch.pkl would run code when restored (it references posix.system); ...
    """


class _NoGlobalsUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        raise UnsafeCheckpointError(f"it references {module}.{name}")


def refuse_unsafe_pickles(checkpoint: str | os.PathLike) -> None:
    """Refuses a checkpoint whose pickle files would import anything when unpickled.

    torchrl's replay buffer restores ``prefetch.pkl`` with plain :func:`pickle.load`,
    which runs whatever a crafted file names (a run directory copied from someone
    else). Ours hold only dicts, tuples and numbers: every ``*.pkl`` is unpickled here
    first with no global allowed; other tensors and states load with
    ``torch.load(weights_only=True)`` or from JSON and memory maps.

    Examples:
        >>> import tempfile, pathlib, pickle, os
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (d / "prefetch.pkl").write_bytes(pickle.dumps({"queue": ()}))
        >>> refuse_unsafe_pickles(d)
        >>> _ = (d / "prefetch.pkl").write_bytes(pickle.dumps(os.system))
        >>> refuse_unsafe_pickles(d)
        Traceback (most recent call last):
        ...
        torchrl_drs.rundir.UnsafeCheckpointError: .../prefetch.pkl would run code when restored (it references posix.system)...
    """
    for path in sorted(Path(checkpoint).rglob("*.pkl")):
        try:
            with path.open("rb") as f:
                _NoGlobalsUnpickler(f).load()
        except UnsafeCheckpointError as err:
            raise UnsafeCheckpointError(
                f"{path} would run code when restored ({err}); this run directory's "
                "checkpoints were not written by torchrl-drs as they are. Fix: resume only "
                "run directories you trust, or start over with resume=false."
            ) from None


def tensor_bytes(components: dict[str, Any]) -> int:
    """About the bytes of tensors a checkpoint of ``components`` writes (no copies made).

    Counts a replay buffer's storage as torchrl writes it: the filled rows with
    :class:`~torchrl_drs.replay.FilledRowsCheckpointer` (the agent's buffer), the whole
    allocated storage otherwise; a component's ``held_bytes()``
    (:class:`~torchrl_drs.buffers.StageBuffers`, whose state dict holds filled rows);
    and the tensors of modules' and optimizers' state dicts.

    Examples:
        >>> import torch
        >>> tensor_bytes({"net": torch.nn.Linear(4, 2), "step": 3})
        40
    """
    import torch

    from torchrl_drs.replay import FilledRowsCheckpointer, filled_bytes

    def storage_bytes(rb: Any) -> int:
        storage = getattr(rb, "storage", None)
        if isinstance(getattr(storage, "checkpointer", None), FilledRowsCheckpointer):
            return filled_bytes(storage)
        data = getattr(storage, "_storage", None)
        return int(data.bytes()) if data is not None and hasattr(data, "bytes") else 0

    total = 0
    for value in components.values():
        total += storage_bytes(value)
        if callable(held := getattr(value, "held_bytes", None)):  # StageBuffers
            total += int(held())
        if isinstance(value, (torch.nn.Module, torch.optim.Optimizer)):
            stack: list[Any] = [value.state_dict()]
            while stack:
                item = stack.pop()
                if isinstance(item, torch.Tensor):
                    total += item.numel() * item.element_size()
                elif isinstance(item, dict):
                    stack.extend(item.values())
                elif isinstance(item, (list, tuple)):
                    stack.extend(item)
    return total


def check_disk_space(directory: str | os.PathLike, need: int, what: str) -> None:
    """Raises ``OSError`` (ENOSPC) with the sizes and a fix when ``directory`` cannot hold ``need`` bytes.

    A checkpoint's storages are written through memory maps: on a full disk the write
    does not raise but kills the process (SIGBUS) with no message, so the trainer
    checks before writing. The margin is 5% + 64 MiB.

    Examples:
        >>> import tempfile
        >>> check_disk_space(tempfile.gettempdir(), 1, "a test")
        >>> check_disk_space(tempfile.gettempdir(), 1 << 62, "a test")
        Traceback (most recent call last):
        ...
        OSError: [Errno 28] a test needs about ...
    """
    import errno

    directory = Path(directory)
    probe = directory
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if free >= need * 1.05 + (64 << 20):
        return
    raise OSError(
        errno.ENOSPC,
        f"{what} needs about {need / 1e9:.2f} GB in {directory}, and {free / 1e9:.2f} GB is "
        "free there. Each checkpoint holds the replay buffer's filled rows (up to "
        "algo.replay.buffer_size, total_steps when null) and checkpoint.keep_last are kept. "
        "Fix: free disk space, set algo.replay.buffer_size (or checkpoint.keep_last=1), or give the run a "
        "directory on a larger disk (hydra.run.dir=...); the previous checkpoint is intact.",
    )


def _crc32(path: Path) -> int:
    crc = 0
    with path.open("rb") as f:
        while chunk := f.read(_CHUNK):
            crc = zlib.crc32(chunk, crc)
    return crc


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file() and p.name != MANIFEST)


def write_manifest(checkpoint: str | os.PathLike) -> Path:
    """Records the size and CRC-32 of every file of ``checkpoint`` in :data:`MANIFEST` (atomic).

    Examples:
        >>> import tempfile, pathlib, json
        >>> d = pathlib.Path(tempfile.mkdtemp()); _ = (d / "a").write_bytes(b"x")
        >>> json.loads(write_manifest(d).read_text())["files"]["a"]["size"]
        1
    """
    folder = Path(checkpoint)
    files = {
        p.relative_to(folder).as_posix(): {"size": p.stat().st_size, "crc32": _crc32(p)}
        for p in _files(folder)
    }
    out = folder / MANIFEST
    tmp = out.with_suffix(".json.tmp")
    with tmp.open("w") as f:
        json.dump({"format": 1, "files": files}, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, out)
    return out


def verify_checkpoint(checkpoint: str | os.PathLike) -> list[str]:
    """What is wrong with ``checkpoint`` against its manifest (``[]``: intact).

    A missing manifest, a missing or extra file, a size or a CRC-32 that differs.

    Examples:
        >>> import tempfile, pathlib
        >>> ckpt = pathlib.Path(tempfile.mkdtemp()) / "checkpoint-000000000010"
        >>> ckpt.mkdir(); _ = (ckpt / "state.pt").write_bytes(b"weights")
        >>> verify_checkpoint(ckpt)  # killed before its manifest was written
        ['drs_manifest.json: missing or unreadable (FileNotFoundError); not known to be complete']
        >>> _ = write_manifest(ckpt)
        >>> verify_checkpoint(ckpt)
        []
        >>> _ = (ckpt / "state.pt").write_bytes(b"weig")  # truncated by a full disk
        >>> _ = (ckpt / "extra.pt").write_bytes(b"?")
        >>> verify_checkpoint(ckpt)
        ['state.pt: 4 bytes (manifest 7)', 'extra.pt: not in the manifest']
    """
    folder = Path(checkpoint)
    try:
        recorded: dict[str, Any] = json.loads((folder / MANIFEST).read_text())["files"]
    except (OSError, ValueError, KeyError) as err:
        return [
            f"{MANIFEST}: missing or unreadable ({type(err).__name__}); not known to be complete"
        ]
    problems = []
    present = {p.relative_to(folder).as_posix(): p for p in _files(folder)}
    for name, rec in recorded.items():
        path = present.get(name)
        if path is None:
            problems.append(f"{name}: missing")
            continue
        size = path.stat().st_size
        if size != rec["size"]:
            problems.append(f"{name}: {size} bytes (manifest {rec['size']})")
        elif (crc := _crc32(path)) != rec["crc32"]:
            problems.append(f"{name}: CRC-32 {crc:#010x} (manifest {rec['crc32']:#010x})")
    problems += [f"{name}: not in the manifest" for name in sorted(set(present) - set(recorded))]
    return problems


def find_intact_checkpoint(
    directory: str | os.PathLike, prefix: str = "checkpoint-"
) -> Path | None:
    """The newest checkpoint of ``directory`` that verifies; damaged ones are warned about.

    Returns ``None`` when ``directory`` holds no checkpoint; raises ``RuntimeError`` when
    it holds some and none is intact.

    Examples:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> for step in (10, 20):
        ...     c = d / f"checkpoint-{step:012d}"; c.mkdir(); _ = (c / "s").write_bytes(b"ok")
        ...     _ = write_manifest(c)
        >>> _ = (d / "checkpoint-000000000020" / "s").write_bytes(b"")  # truncated
        >>> import warnings
        >>> with warnings.catch_warnings(record=True) as w:
        ...     warnings.simplefilter("always")
        ...     find_intact_checkpoint(d).name, len(w)
        ('checkpoint-000000000010', 1)
    """
    folder = Path(directory)
    candidates = sorted(
        (p for p in folder.glob(f"{prefix}*") if p.is_dir()), key=lambda p: p.name, reverse=True
    )
    if not candidates:
        return None
    for path in candidates:
        problems = verify_checkpoint(path)
        if not problems:
            return path
        warnings.warn(
            f"checkpoint {path} is damaged or incomplete, skipped: {'; '.join(problems[:3])}"
            + (f" (+{len(problems) - 3} more)" if len(problems) > 3 else ""),
            RuntimeWarning,
            stacklevel=2,
        )
    raise RuntimeError(
        f"no intact checkpoint in {folder} ({len(candidates)} checked, all damaged or "
        "incomplete; see the warnings above). Fix: restore the run directory from a backup, "
        "or start over with resume=false (or another hydra.run.dir)."
    )


class RunDirLock:
    """Holds ``<run_dir>/.lock`` (``flock``) while a run writes ``run_dir``.

    Examples:
        >>> import tempfile
        >>> d = tempfile.mkdtemp()
        >>> with RunDirLock(d):
        ...     RunDirLock(d).acquire()
        Traceback (most recent call last):
        ...
        torchrl_drs.rundir.RunDirLockedError: run directory ... is in use by process ...
    """

    def __init__(self, run_dir: str | os.PathLike) -> None:
        self.path = Path(run_dir) / ".lock"
        self._fd: int | None = None

    def acquire(self) -> RunDirLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunDirLockedError(
                f"run directory {self.path.parent} is in use by process {holder} (it holds "
                f"{self.path}). Two processes must not write one run. Fix: wait for it or stop "
                "it (a killed process releases the lock), or use another hydra.run.dir."
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunDirLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
