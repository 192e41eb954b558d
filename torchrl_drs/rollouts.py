"""Whole episodes of a policy on a batched env: each env's first episode per round.

:func:`rollout_first_episodes` is the one rollout loop behind the trainer's periodic
evaluation (:func:`~torchrl_drs.metrics.evaluate`), ``drs-inspect``'s policy episodes
(:func:`~torchrl_drs.inspection.rollout_episodes`) and the per-object recipes: it
rolls ``horizon`` steps per round until it has the episodes asked for, keeps each env's
steps up to and including its first ``done``, and records which model (object, faucet,
cabinet) each episode ran on, for envs that report them
(:attr:`~torchrl_drs.envs.ManiSkillEnv.model_ids`).

Examples:
    >>> from torchrl.envs import TransformedEnv
    >>> from torchrl_drs import StageIndicatorTransform
    >>> from torchrl_drs.envs.toy.point_pick_place import FAMILY, PointPickPlaceEnv
    >>> env = TransformedEnv(PointPickPlaceEnv(num_envs=2, seed=0, max_steps=5),
    ...                      StageIndicatorTransform(dict(FAMILY.indicators)))
    >>> eps = rollout_first_episodes(env, None, 3, horizon=5, keys=[("next", "stage")])
    >>> eps.rollout.batch_size, eps.valid.sum(-1).tolist(), eps.model_ids
    (torch.Size([3, 5]), [5, 5, 5], [None, None, None])
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.envs import EnvBase

__all__ = ["FirstEpisodes", "rollout_first_episodes"]


@dataclass
class FirstEpisodes:
    """Episodes stacked along the first dim: the rollout's entries, the valid steps, the models.

    Attributes:
        rollout: the rollout's entries (all of them, or the ``keys`` asked for), shape
            ``[E, T]``, on CPU: ``E`` episodes of ``T = horizon`` steps.
        valid: ``[E, T]`` bool, the steps up to and including each episode's first
            ``done``; the steps after it belong to the env's next episode.
        model_ids: the model each episode ran on (``None`` for an env without a model set).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> eps = FirstEpisodes(
        ...     TensorDict({"x": torch.tensor([[1.0, 2.0, 3.0]])}, batch_size=[1, 3]),
        ...     torch.tensor([[True, True, False]]), [None])
        >>> eps.at_end("x").tolist()
        [2.0]
    """

    rollout: TensorDictBase
    valid: torch.Tensor
    model_ids: list[str | None]

    def at_end(self, key: NestedKey) -> torch.Tensor:
        """``key``'s value at each episode's last valid step, ``[E, ...]``."""
        value = self.rollout[key]
        value = value.reshape(*self.valid.shape, *value.shape[self.valid.ndim :])
        last = (self.valid.long().sum(-1) - 1).clamp_min(0)  # the first episode's end
        return value[torch.arange(len(last)), last]


def rollout_first_episodes(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase] | None,
    episodes: int,
    horizon: int,
    *,
    keys: Sequence[NestedKey] | None = None,
    new_models: bool | None = None,
) -> FirstEpisodes:
    """Each env's first episode of each round of ``horizon`` steps, ``episodes`` of them in all.

    A round resets every env (so the models it loads can be read), then rolls
    ``horizon`` steps without auto-reset; ``ceil(episodes / num_envs)`` rounds. Runs
    under ``torch.no_grad()``; the caller sets the exploration type.

    Args:
        env: a batched env (an unbatched one counts as one env); its rollout must carry
            ``("next", "done")``.
        policy: what :meth:`~torchrl.envs.EnvBase.rollout` takes (``None``: random actions).
        episodes: how many episodes to return.
        horizon: steps per round: an episode longer than this is cut at ``horizon``.
        keys: the rollout entries to keep (default: all); a key the rollout lacks is skipped.
        new_models: ask the env to load new models before every round
            (:meth:`~torchrl_drs.envs.ManiSkillEnv.request_reconfigure`), so ``episodes``
            episodes cover up to ``episodes`` models instead of the few the env would
            reconfigure to on its own. Default: when the env has a model set.

    Raises:
        ValueError: ``new_models=True`` for an env that cannot load new models.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_drs import StageIndicatorTransform
        >>> from torchrl_drs.envs.toy.point_pick_place import FAMILY, PointPickPlaceEnv
        >>> env = TransformedEnv(PointPickPlaceEnv(num_envs=4, seed=0, max_steps=3),
        ...                      StageIndicatorTransform(dict(FAMILY.indicators)))
        >>> eps = rollout_first_episodes(env, None, 6, horizon=5)
        >>> eps.valid.sum(-1).tolist()  # max_steps 3: steps 4 and 5 are the next episode's
        [3, 3, 3, 3, 3, 3]
        >>> eps.at_end(("next", "done")).squeeze(-1).all().item()
        True
    """
    n_envs = env.batch_size[0] if env.batch_size else 1
    base = getattr(env, "base_env", env)

    def models_now() -> list[str | None]:
        ids = getattr(base, "model_ids", None) or [None] * n_envs
        return [None if m is None else str(m) for m in ids]

    can_renew = hasattr(base, "request_reconfigure")
    if new_models is None:
        new_models = can_renew and any(m is not None for m in models_now())
    elif new_models and not can_renew:
        raise ValueError(
            f"new_models=True: {type(base).__name__} cannot load new models (it has no "
            "request_reconfigure()); pass new_models=False or None"
        )
    parts, valid, models = [], [], []
    with torch.no_grad():
        for _ in range(math.ceil(episodes / n_envs)):
            if new_models:
                base.request_reconfigure()
            td = env.reset()  # what rollout's auto_reset does, so the models can be read
            models += models_now()
            roll = env.rollout(
                horizon, policy, tensordict=td, auto_reset=False, break_when_any_done=False
            )
            if not env.batch_size:
                roll = roll.unsqueeze(0)
            done = roll["next", "done"].reshape(roll.shape).long()
            valid.append(((done.cumsum(-1) - done) == 0).cpu())  # no done strictly before
            if keys is not None:
                roll = roll.select(*keys, strict=False)
            parts.append(roll.cpu())
    return FirstEpisodes(
        torch.cat(parts)[:episodes], torch.cat(valid)[:episodes], models[:episodes]
    )
