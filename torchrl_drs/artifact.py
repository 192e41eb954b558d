"""Reward artifacts: save, load (safely), check against an env, import the reference format.

A reward artifact is the learned reward alone: the discriminator heads, their
``trained`` / ``done`` masks and the metadata that says what they were trained on
(observation key and size, number of stages, indicator names, formulation, task
family, package versions). Run checkpoints (agent, optimizers, replay and stage
buffers, RNG states) are torchrl's, written by :mod:`torchrl_drs.trainer`; they are not
handled here. Up to 0.1 this module was ``torchrl_drs.checkpoint``; that path still
imports, with a ``DeprecationWarning``, for one more release.
"""

from __future__ import annotations

import os
import re
import tempfile
from importlib import metadata as _importlib_metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torchrl.data.tensor_specs import Composite
from torchrl.envs import EnvBase

from torchrl_drs.modules import StageDiscriminator

if TYPE_CHECKING:
    from torchrl_drs.gail import GAILDiscriminator

__all__ = [
    "REWARD_FORMAT",
    "RewardCompatibilityError",
    "atomic_torch_save",
    "check_compatible",
    "import_reference_checkpoint",
    "load_reward",
    "save_reward",
]

#: Tag written into every reward artifact; bumped on an incompatible change.
REWARD_FORMAT = "torchrl_drs.reward/1"


class RewardCompatibilityError(ValueError):
    """A reward artifact does not fit the env it is asked to reward.

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded, Composite, Unbounded
        >>> spec = Composite(observation=Unbounded(shape=(12,)),
        ...                  stage=Bounded(0, 3, shape=(1,), dtype=torch.long))
        >>> check_compatible({"obs_dim": 12, "n_stages": 2}, spec)  # a K=2 reward, a K=3 env
        Traceback (most recent call last):
        ...
        torchrl_drs.artifact.RewardCompatibilityError: Number of stages mismatch: the reward has K=2 stages, the env's stage index runs 0..3 (K=3).
    """


def _versions() -> dict[str, str]:
    out = {}
    for pkg in ("torchrl-drs", "torch", "torchrl", "tensordict", "mani-skill"):
        try:
            out[pkg] = _importlib_metadata.version(pkg)
        except _importlib_metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` that never leaves a partial file: write a temp file, fsync, rename.

    Examples:
        >>> import tempfile, torch
        >>> with tempfile.TemporaryDirectory() as d:
        ...     p = atomic_torch_save({"x": torch.ones(2)}, f"{d}/a.pt")
        ...     torch.load(p, weights_only=True)["x"]
        tensor([1., 1.])
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def save_reward(
    path: str | os.PathLike,
    discriminator: StageDiscriminator | GAILDiscriminator,
    **metadata: Any,
) -> Path:
    """Saves a learned reward: the heads, their masks and what they were trained on.

    ``obs_dim``, ``n_stages``, ``hidden`` and the package versions are always
    recorded; pass the rest as keyword arguments, typically ``observation_key``,
    ``stage_key``, ``formulation``, ``indicator_names`` and ``task_family``.
    Values must be plain Python data (str, int, float, bool, None, lists, tuples,
    dicts) so that the file loads with ``torch.load(weights_only=True)``.

    Returns:
        the path written (atomically).

    Examples:
        >>> import tempfile
        >>> disc = StageDiscriminator(obs_dim=4, n_stages=2)
        >>> with tempfile.TemporaryDirectory() as d:
        ...     p = save_reward(f"{d}/reward.pt", disc, indicator_names=["grasped"], task_family="demo")
        ...     disc2, meta = load_reward(p)
        >>> meta["n_stages"], meta["indicator_names"], disc2.obs_dim
        (2, ['grasped'], 4)
    """
    meta = {
        "observation_key": "observation",
        "stage_key": "stage",
        "formulation": "drs",
        "indicator_names": None,
        "task_family": None,
    }
    meta.update(metadata)
    meta.update(
        obs_dim=discriminator.obs_dim,
        n_stages=discriminator.n_stages,
        hidden=discriminator.hidden,
        versions=_versions(),
    )
    state = {k: v.detach().cpu() for k, v in discriminator.state_dict().items()}
    return atomic_torch_save({"format": REWARD_FORMAT, "state_dict": state, "metadata": meta}, path)


def load_reward(
    path: str | os.PathLike, map_location: str | torch.device = "cpu"
) -> tuple[StageDiscriminator | GAILDiscriminator, dict[str, Any]]:
    """Loads a reward artifact written by :func:`save_reward` (``weights_only=True``).

    Returns:
        ``(discriminator, metadata)``: a :class:`~torchrl_drs.StageDiscriminator`, or a
        :class:`~torchrl_drs.gail.GAILDiscriminator` for an artifact of formulation
        ``"gail_stages"``. The discriminator keeps its saved
        ``trained`` / ``done`` masks (call :meth:`StageDiscriminator.mark_all_trained`
        to freeze it for reuse).

    Examples:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as d:
        ...     _ = save_reward(f"{d}/r.pt", StageDiscriminator(3, 1).mark_all_trained())
        ...     load_reward(f"{d}/r.pt")[0].trained
        tensor([True])
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Reward artifact {str(path)!r} does not exist.")
    try:
        obj = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # corrupt file, foreign pickle, truncated write...
        raise ValueError(
            f"Could not read reward artifact {str(path)!r} ({type(err).__name__}: {err}). "
            "It is corrupt or not a torchrl-drs reward file."
        ) from err
    if not isinstance(obj, dict) or obj.get("format") != REWARD_FORMAT:
        found = obj.get("format") if isinstance(obj, dict) else type(obj).__name__
        hint = (
            " It looks like a reference-implementation checkpoint: use "
            "import_reference_checkpoint(path, n_stages)."
            if isinstance(obj, dict) and "discriminator" in obj
            else ""
        )
        raise ValueError(
            f"{str(path)!r} is not a torchrl-drs reward artifact: expected format "
            f"{REWARD_FORMAT!r}, found {found!r}.{hint}"
        )
    meta = obj["metadata"]
    if meta.get("formulation") == "gail_stages":  # the appendix E.2 baseline's discriminator
        from torchrl_drs.gail import GAILDiscriminator

        disc = GAILDiscriminator(meta["obs_dim"], meta["n_stages"], meta.get("hidden", 32))
    else:
        disc = StageDiscriminator(meta["obs_dim"], meta["n_stages"], meta.get("hidden", 32))
    disc.load_state_dict(obj["state_dict"])
    return disc.to(map_location), meta


def _find_stage_indicator_transform(env: EnvBase):
    from torchrl_drs.stages import StageIndicatorTransform

    transform = getattr(env, "transform", None)
    if transform is None:
        return None
    candidates = list(transform) if hasattr(transform, "__iter__") else [transform]
    for t in candidates:
        if isinstance(t, StageIndicatorTransform):
            return t
    return None


def check_compatible(
    metadata: dict[str, Any],
    env_or_spec: EnvBase | Composite,
    *,
    indicator_names: list[str] | None = None,
) -> None:
    """Raises :class:`RewardCompatibilityError` if a reward artifact does not fit an env.

    Checks that the env's observation spec has the artifact's observation key
    with ``obs_dim`` features, a stage entry whose range is ``0..K`` with the
    artifact's ``K``, and (when known: given here, or read from the env's
    :class:`~torchrl_drs.StageIndicatorTransform`) the same indicator names in the
    same order. The message names both sides.

    Args:
        metadata (dict): the artifact's metadata (from :func:`load_reward`).
        env_or_spec (EnvBase or Composite): the env, or its observation spec.
        indicator_names (list of str, optional): the env's indicator names, when
            ``env_or_spec`` cannot tell them.

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded, Composite, Unbounded
        >>> spec = Composite(observation=Unbounded(shape=(5,)), stage=Bounded(0, 2, shape=(1,), dtype=torch.long))
        >>> check_compatible({"obs_dim": 5, "n_stages": 2, "observation_key": "observation", "stage_key": "stage"}, spec)
        >>> check_compatible({"obs_dim": 6, "n_stages": 2}, spec)
        Traceback (most recent call last):
        ...
        torchrl_drs.artifact.RewardCompatibilityError: ...
    """
    if isinstance(env_or_spec, EnvBase):
        spec = env_or_spec.observation_spec
        if indicator_names is None:
            t = _find_stage_indicator_transform(env_or_spec)
            if t is not None:
                indicator_names = t.indicator_names
    elif isinstance(env_or_spec, Composite):
        spec = env_or_spec
    else:
        raise TypeError(
            f"check_compatible: expected an EnvBase or a Composite spec, got {type(env_or_spec).__name__}."
        )
    obs_key = metadata.get("observation_key", "observation")
    stage_key = metadata.get("stage_key", "stage")
    keys = set(spec.keys(True, True))
    if obs_key not in keys:
        raise RewardCompatibilityError(
            f"The reward reads observation key {obs_key!r}, which the env does not have "
            f"(env observation keys: {sorted(map(str, keys))})."
        )
    env_dim = spec[obs_key].shape[-1]
    if env_dim != metadata["obs_dim"]:
        raise RewardCompatibilityError(
            f"Observation size mismatch for {obs_key!r}: the reward was trained on "
            f"{metadata['obs_dim']} features, the env gives {env_dim}. The reward "
            f"belongs to task family {metadata.get('task_family')!r}; use it with an env of "
            "that family (with its StageIndicatorTransform appended)."
        )
    if stage_key not in keys:
        raise RewardCompatibilityError(
            f"The env has no stage key {stage_key!r}: append the family's "
            "StageIndicatorTransform before the reward."
        )
    stage_spec = spec[stage_key]
    high = getattr(getattr(stage_spec, "space", None), "high", None)
    if high is not None:
        env_k = int(torch.as_tensor(high).max())
        if env_k != metadata["n_stages"]:
            raise RewardCompatibilityError(
                f"Number of stages mismatch: the reward has K={metadata['n_stages']} stages, "
                f"the env's stage index runs 0..{env_k} (K={env_k})."
            )
    saved = metadata.get("indicator_names")
    if saved is not None and indicator_names is not None and list(saved) != list(indicator_names):
        raise RewardCompatibilityError(
            f"Stage indicator mismatch: the reward was trained with indicators {list(saved)}, "
            f"the env has {list(indicator_names)}."
        )


_REF_KEY = re.compile(r"^nets\.(\d+)\.(0\.weight|0\.bias|2\.weight|2\.bias)$")


def import_reference_checkpoint(path: str | os.PathLike, n_stages: int) -> StageDiscriminator:
    """Reads a learned-reward checkpoint of the reference DrS implementation.

    These are the ``.pt`` files released with the reference implementation (MIT,
    ManiSkill2): ``PickAndPlace.pt``, ``TurnFaucet.pt`` and ``OpenCabinetDoor.pt``,
    with ``K`` = 3, 2 and 3. Their observation layouts are ManiSkill2's, so they serve
    to check formats and the reward arithmetic, not to reward ManiSkill3 envs.

    The format is ``{"discriminator": state_dict}`` with ``nets.{k}.0.weight``
    ``[32, obs_dim]``, ``nets.{k}.0.bias``, ``nets.{k}.2.weight`` ``[1, 32]`` and
    ``nets.{k}.2.bias`` for ``k`` in ``0..K-1`` (tensors may be saved on CUDA;
    they are mapped to the CPU). Loaded with ``weights_only=True``; every head is
    marked trained and done.

    Args:
        path: the ``.pt`` file.
        n_stages (int): the ``K`` the file must contain.

    Examples:
        >>> import tempfile, torch
        >>> ref = {f"nets.{k}.{n}": torch.zeros(s) for k in range(2)
        ...        for n, s in [("0.weight", (32, 6)), ("0.bias", (32,)), ("2.weight", (1, 32)), ("2.bias", (1,))]}
        >>> with tempfile.TemporaryDirectory() as d:
        ...     torch.save({"discriminator": ref}, f"{d}/ref.pt")
        ...     disc = import_reference_checkpoint(f"{d}/ref.pt", n_stages=2)
        >>> disc.obs_dim, disc.trained
        (6, tensor([True, True]))
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Reference checkpoint {str(path)!r} does not exist.")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise ValueError(f"Could not read reference checkpoint {str(path)!r}: {err}") from err
    state = obj.get("discriminator", obj) if isinstance(obj, dict) else None
    if not isinstance(state, dict):
        raise ValueError(f"{str(path)!r}: expected a dict with a 'discriminator' state_dict.")
    heads: dict[int, dict[str, torch.Tensor]] = {}
    for key, value in state.items():
        match = _REF_KEY.match(key)
        if match is None:
            raise ValueError(f"{str(path)!r}: unexpected key {key!r} in the reference state_dict.")
        heads.setdefault(int(match.group(1)), {})[match.group(2)] = value
    if sorted(heads) != list(range(n_stages)):
        raise ValueError(
            f"{str(path)!r} holds heads {sorted(heads)}, expected n_stages={n_stages} "
            f"(heads 0..{n_stages - 1})."
        )
    w = heads[0].get("0.weight")
    if w is None:
        raise ValueError(f"{str(path)!r}: head 0 has no '0.weight'.")
    disc = StageDiscriminator(obs_dim=w.shape[1], n_stages=n_stages, hidden=w.shape[0])
    for k, head in heads.items():
        disc.load_head_state_dict(k, head)
    return disc.mark_all_trained()
