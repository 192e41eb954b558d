"""Replay storage pieces torchrl does not have: a faster gather, a checkpointer that writes only the filled rows, the keys worth storing."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.checkpointers import TensorStorageCheckpointer

__all__ = ["FilledRowsCheckpointer", "GatherStorage", "filled_bytes", "replay_keys"]


def replay_keys(loss: Any, replay_buffer: ReplayBuffer) -> list[NestedKey] | None:
    """The entries of a transition the replay buffer needs: the loss's inputs and what its transforms read.

    A collector's batch carries more than an update reads: the policy's ``loc`` and
    ``scale``, the collector's trajectory ids, and every info entry of the env at both
    the root and under ``"next"`` (29 entries on a ManiSkill pick-and-place env, 7 of
    which SAC reads). Storing only the needed ones makes every extend, sample and
    checkpoint move less. The loss's ``in_keys`` (torchrl's losses declare them) plus
    what each replay transform reads, less what a transform writes at sample time (a
    sample-time reward replaces the stored one). A transform states both as
    ``replay_in_keys`` / ``replay_out_keys`` (:class:`~torchrl_drs.StageRewardTransform`:
    the next state's observation and stage in, its reward out); for one that does not,
    its ``in_keys`` at the root and under ``"next"`` are kept and nothing is left out.
    ``None`` (store everything) when the loss declares no ``in_keys``.

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded, LazyTensorStorage, ReplayBuffer
        >>> from torchrl_drs import StageDiscriminator, StageRewardTransform
        >>> from torchrl_drs.agents import SACAgent
        >>> agent = SACAgent(3, Bounded(-1.0, 1.0, shape=(2,)), hidden=8, depth=1)
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(10))
        >>> sorted(map(str, replay_keys(agent.loss, rb)))  # doctest: +NORMALIZE_WHITESPACE
        ["('next', 'done')", "('next', 'observation')", "('next', 'reward')",
         "('next', 'terminated')", 'action', 'observation']
        >>> rb = rb.append_transform(StageRewardTransform(StageDiscriminator(3, 2)))
        >>> sorted(map(str, replay_keys(agent.loss, rb)))  # doctest: +NORMALIZE_WHITESPACE
        ["('next', 'done')", "('next', 'observation')", "('next', 'stage')",
         "('next', 'terminated')", 'action', 'observation']
    """
    in_keys = getattr(loss, "in_keys", None)
    if in_keys is None:
        return None
    # keys in tensordict's canonical form (unravel_key: "a", ("next", "a")), so each is one entry
    keys: dict[NestedKey, None] = dict.fromkeys(unravel_key(k) for k in in_keys)
    read: set[NestedKey] = set()
    written: set[NestedKey] = set()
    transform = replay_buffer.transform
    for t in getattr(transform, "transforms", [transform] if transform is not None else []):
        t_in = getattr(t, "replay_in_keys", None)
        if t_in is None:  # a transform that does not say: its in_keys, at both levels
            t_in = [k for key in getattr(t, "in_keys", None) or [] for k in (key, ("next", key))]
        else:
            written.update(unravel_key(k) for k in getattr(t, "replay_out_keys", None) or [])
        for key in map(unravel_key, t_in):
            keys[key] = None
            read.add(key)
    return [key for key in keys if key in read or key not in written]


class GatherStorage(LazyTensorStorage):
    """torchrl's :class:`~torchrl.data.LazyTensorStorage`, gathering a sample's rows with one ``index_select`` per entry.

    torchrl's ``get`` first slices the storage's TensorDict to its filled rows, then
    indexes that with advanced indexing, entry by entry; for the replay sample of an
    update (a 1-D index tensor) this one gathers each entry's filled rows with
    ``index_select``: the same rows (an index past the filled rows still raises; a
    negative one, which torchrl's would count from the end, raises too; samplers give
    neither), 41 us instead of 63 us for 6 entries x 256 rows on these CPUs (measured,
    once per SAC update), and builds the sample with the ``TensorDict`` constructor
    rather than ``apply`` (56 against 82 us for 7 entries). Any other index (ints,
    slices, masks, ...) takes torchrl's ``get``. The sampler's index draw is torchrl's
    ``torch.randint`` called directly (:meth:`_rand_given_ndim`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> rb = ReplayBuffer(storage=GatherStorage(100), batch_size=4)
        >>> _ = rb.extend(TensorDict(x=torch.arange(10.0), next=TensorDict(
        ...     x=torch.arange(10.0) + 1, batch_size=[10]), batch_size=[10]))
        >>> rows = rb.storage.get(torch.tensor([3, 0]))
        >>> rows["x"], rows["next", "x"]
        (tensor([3., 0.]), tensor([4., 1.]))
        >>> rb.storage.get(torch.tensor([10]))  # past the 10 filled rows
        Traceback (most recent call last):
        ...
        IndexError: index out of range in self
    """

    def _rand_given_ndim(self, batch_size: int) -> Any:
        """The sampler's index draw: torchrl's ``torch.randint`` over the filled rows, called directly.

        torchrl wraps this draw in ``torch.compiler.disable`` (against recompiles when the
        sampling is compiled); outside ``torch.compile`` that wrapper only costs time,
        ~5 us a call (a cProfile of ``rb.sample()``; the draw itself, a ``randint`` of 256
        rows, ~3 us). The same call on the same generator, so the same rows;
        multi-dimensional storages and compiled code take torchrl's.
        """
        if self.ndim != 1 or torch.compiler.is_compiling():
            return super()._rand_given_ndim(batch_size)
        return torch.randint(
            0, len(self), (batch_size,), generator=self._rng, device=getattr(self, "device", None)
        )

    def get(self, index: Any) -> Any:
        storage = self._storage
        if (
            isinstance(index, torch.Tensor)
            and index.ndim == 1
            and index.dtype == torch.long
            and self.initialized
            and is_tensor_collection(storage)
            and index.device == storage.device
        ):
            rows = _gather_rows(storage, self._len_along_dim0, index)
            if rows is not None:
                return rows
        return super().get(index)


def _gather_rows(td: TensorDictBase, n: int, index: torch.Tensor) -> TensorDict | None:
    """``td[:n][index]`` for a 1-D index, built with the ``TensorDict`` constructor; ``None`` if not plain.

    The same tensors as ``td.apply(lambda x: x[:n].index_select(0, index))``, which
    spent ~25 us a sample (6 entries) in tensordict's generic apply machinery around
    the gathers (measured against this constructor). Entries other than tensors and
    plain nested ``TensorDict`` s (non-tensor data, tensorclasses, ...) give ``None``:
    the caller takes torchrl's path.
    """
    out: dict[str, torch.Tensor | TensorDict] = {}
    for key, value in td.items():
        if type(value) is TensorDict:
            value = _gather_rows(value, n, index)
            if value is None:
                return None
        elif type(value) is torch.Tensor:
            value = value[:n].index_select(0, index)
        else:
            return None
        out[key] = value
    return TensorDict(out, batch_size=[index.shape[0]], device=td.device)


class FilledRowsCheckpointer(TensorStorageCheckpointer):
    """torchrl's :class:`TensorStorageCheckpointer` that writes only the rows a storage holds.

    torchrl's checkpointer memory-maps the whole storage, which a
    :class:`~torchrl.data.LazyTensorStorage` allocates at its capacity on the first
    write: a run whose replay capacity is its ``total_steps`` (the default, as in the
    paper) writes every checkpoint at full size however little it has collected
    (about 3 GB at the paper's 6M-step reuse budget, per checkpoint kept). This one
    writes rows ``[0, len)``: a storage that has not wrapped holds exactly those, and
    one that has wrapped holds all its rows; an empty storage is saved as empty. The
    files keep torchrl's layout (a memory-mapped TensorDict plus
    ``storage_metadata.json``, with the capacity added), and this checkpointer also
    reads torchrl's full-size checkpoints; torchrl's cannot read a partly filled one of
    these (it expects the whole storage). Loading allocates the storage at its
    capacity as usual and copies the saved rows in; a buffer that had wrapped must be
    loaded at its own capacity (its write cursor points into it). Multi-dimensional
    (``ndim > 1``) and pytree storages and save/load hooks are left to torchrl's
    checkpointer.

    Examples:
        >>> import tempfile, torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer
        >>> def make():
        ...     return ReplayBuffer(storage=LazyTensorStorage(1000),
        ...                         checkpointer=FilledRowsCheckpointer())
        >>> rb = make()
        >>> _ = rb.extend(TensorDict(x=torch.arange(10.0), batch_size=[10]))
        >>> d = tempfile.mkdtemp()
        >>> rb.dumps(d)
        >>> back = make()
        >>> back.loads(d)
        >>> TensorDict.load_memmap(d + "/storage").batch_size[0]  # rows on disk
        10
        >>> len(back), back.storage.max_size, back[:10]["x"].sum().item()
        (10, 1000, 45.0)
    """

    def dumps(self, storage: Any, path: str | Path) -> None:
        n = int(storage._len)
        path = Path(path)
        if not n:  # torchrl's refuses an uninitialised storage; an empty one loads as empty
            path.mkdir(exist_ok=True)
            return self._write_metadata(path, {}, is_pytree=False, length=0)
        if self._save_hooks or storage.ndim != 1 or not is_tensor_collection(storage._storage):
            return super().dumps(storage, path)
        path.mkdir(exist_ok=True)
        # a view: memmap() writes its rows to disk without another in-memory copy
        storage._storage[:n].memmap(path, copy_existing=True)
        self._write_metadata(path, {"max_size": int(storage.max_size)}, is_pytree=False, length=n)

    def loads(self, storage: Any, path: str | Path) -> None:
        path = Path(path)
        with open(path / "storage_metadata.json") as file:
            meta = json.load(file)
        n = int(meta["len"])
        if self._load_hooks or not n or meta["is_pytree"] or storage.ndim != 1:
            return super().loads(storage, path)
        saved = TensorDict.load_memmap(path)
        if saved.batch_size[0] < n:
            raise ValueError(
                f"replay checkpoint {path}: storage_metadata.json says len={n} but the "
                f"saved storage has {saved.batch_size[0]} rows; the checkpoint is "
                "incomplete. Resume from an earlier checkpoint (or start the run anew)."
            )
        if n > storage.max_size:
            raise ValueError(
                f"replay checkpoint {path}: {n} saved rows do not fit this storage's "
                f"capacity {storage.max_size}. Resume with the capacity the run was "
                "saved with (algo.replay.buffer_size)."
            )
        saved_size = (meta.get("metadata") or {}).get("max_size")
        if saved_size is not None and n == int(saved_size) and storage.max_size != n:
            raise ValueError(
                f"replay checkpoint {path}: the buffer had wrapped at its capacity {n} (its "
                f"write cursor points into those rows); this storage has capacity "
                f"{storage.max_size}. Resume with the capacity the run was saved with "
                "(algo.replay.buffer_size)."
            )
        if not storage.initialized:
            storage._init(saved[0])
        # rows [0, n) of a torchrl full-size checkpoint are its filled rows too
        storage._storage[:n].update_(saved[:n])
        storage._len = n


def filled_bytes(storage: Any) -> int:
    """Bytes of the rows a :class:`~torchrl.data.TensorStorage` holds (what :class:`FilledRowsCheckpointer` writes).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage
        >>> s = LazyTensorStorage(100)
        >>> s.set(range(5), TensorDict(x=torch.zeros(5, 2), batch_size=[5]))
        >>> filled_bytes(s)
        40
    """
    data = getattr(storage, "_storage", None)
    if data is None or not hasattr(data, "bytes") or not len(storage):
        return 0
    return int(data[: len(storage)].bytes())
