"""Deprecated: the reward-artifact module is now :mod:`torchrl_drs.artifact`.

``torchrl_drs.checkpoint`` held reward artifacts, not run checkpoints (those are
torchrl's, written by the trainer), hence the rename. This alias re-exports the same
objects and emits a ``DeprecationWarning`` when imported; it goes away in the next
release. Import from :mod:`torchrl_drs.artifact` (or from :mod:`torchrl_drs`) instead.

Examples:
    >>> import warnings
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore", DeprecationWarning)
    ...     from torchrl_drs.checkpoint import load_reward
    >>> import torchrl_drs.artifact
    >>> load_reward is torchrl_drs.artifact.load_reward
    True
"""

from __future__ import annotations

import warnings

from torchrl_drs.artifact import (
    REWARD_FORMAT,
    RewardCompatibilityError,
    atomic_torch_save,
    check_compatible,
    import_reference_checkpoint,
    load_reward,
    save_reward,
)

__all__ = [
    "REWARD_FORMAT",
    "RewardCompatibilityError",
    "atomic_torch_save",
    "check_compatible",
    "import_reference_checkpoint",
    "load_reward",
    "save_reward",
]


warnings.warn(
    "torchrl_drs.checkpoint was renamed torchrl_drs.artifact (it holds reward artifacts, "
    "not run checkpoints); import from torchrl_drs.artifact. The old path goes away in "
    "the next release.",
    DeprecationWarning,
    stacklevel=2,  # the importing line (warnings skips importlib's own frames)
)
