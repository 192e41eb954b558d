"""Demonstrations: the reference implementation's .pkl format, read without running code."""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

__all__ = ["UnsafePickleError", "load_reference_demos", "restricted_load"]

# The only globals a pickle of plain numpy arrays needs (numpy 1 and numpy 2 names).
_ALLOWED_GLOBALS = {
    ("numpy", "dtype"),
    ("numpy", "ndarray"),
    ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
}


class UnsafePickleError(pickle.UnpicklingError):
    """A pickle asked for something other than plain numpy arrays."""


class _NumpyOnlyUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in _ALLOWED_GLOBALS:
            raise UnsafePickleError(
                f"Refusing to load {module}.{name}: this file may run code when unpickled. "
                "Only numpy arrays, lists, dicts and numbers are accepted in demo files."
            )
        return super().find_class(module, name)


def restricted_load(data: bytes) -> Any:
    """Unpickles ``data`` allowing only what numpy arrays need; object arrays are refused.

    Examples:
        >>> import pickle, numpy as np
        >>> restricted_load(pickle.dumps([{"x": np.ones(2)}]))[0]["x"]
        array([1., 1.])
        >>> restricted_load(pickle.dumps(print))
        Traceback (most recent call last):
        ...
        torchrl_drs.demos.UnsafePickleError: Refusing to load builtins.print: ...
    """
    obj = _NumpyOnlyUnpickler(io.BytesIO(data)).load()
    _reject_object_arrays(obj)
    return obj


def _reject_object_arrays(obj: Any) -> None:
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise UnsafePickleError("Refusing a numpy array of Python objects in a demo file.")
    elif isinstance(obj, dict):
        for v in obj.values():
            _reject_object_arrays(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            _reject_object_arrays(v)


def load_reference_demos(path: str | os.PathLike) -> TensorDict:
    """Loads the reference DrS demo file (a pickled list of ``{"observations": [T+1 arrays]}``).

    The file is read through a restricted unpickler (:func:`restricted_load`):
    anything but numpy arrays raises :class:`UnsafePickleError` before any of it
    runs.

    Returns:
        a TensorDict with one row per transition: ``("next", "observation")``
        (float32, each trajectory's observations after the first) and
        ``"episode"`` (int64, the trajectory index).

    Examples:
        >>> import pickle, tempfile, numpy as np
        >>> demos = [{"observations": [np.zeros(3), np.ones(3), np.ones(3)]}]
        >>> with tempfile.NamedTemporaryFile(suffix=".pkl") as f:
        ...     _ = f.write(pickle.dumps(demos)); f.flush()
        ...     td = load_reference_demos(f.name)
        >>> td["next", "observation"].shape, td["episode"].tolist()
        (torch.Size([2, 3]), [0, 0])
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Demo file {str(path)!r} does not exist.")
    obj = restricted_load(path.read_bytes())
    if not isinstance(obj, list) or not obj:
        raise ValueError(
            f"{str(path)!r}: expected a non-empty list of trajectories, got {type(obj).__name__}."
        )
    obs_rows, episodes = [], []
    dim = None
    for i, traj in enumerate(obj):
        if not isinstance(traj, dict) or "observations" not in traj:
            raise ValueError(f"{str(path)!r}: trajectory {i} has no 'observations' entry.")
        arr = np.asarray(np.stack([np.asarray(o) for o in traj["observations"]]), dtype=np.float32)
        if arr.ndim != 2 or arr.shape[0] < 2:
            raise ValueError(
                f"{str(path)!r}: trajectory {i} observations have shape {arr.shape}; "
                "expected [T+1, obs_dim] with T >= 1."
            )
        if dim is None:
            dim = arr.shape[1]
        elif arr.shape[1] != dim:
            raise ValueError(
                f"{str(path)!r}: trajectory {i} has obs_dim {arr.shape[1]}, earlier ones {dim}."
            )
        obs_rows.append(torch.from_numpy(arr[1:]))
        episodes.append(torch.full((arr.shape[0] - 1,), i, dtype=torch.long))
    obs = torch.cat(obs_rows)
    if not torch.isfinite(obs).all():
        raise ValueError(f"{str(path)!r}: demo observations contain NaN or inf.")
    return TensorDict(
        next=TensorDict(observation=obs, batch_size=obs.shape[:1]),
        episode=torch.cat(episodes),
        batch_size=obs.shape[:1],
    )
