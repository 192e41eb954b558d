"""What our ManiSkill task subclasses share (imported after ManiSkill, from their ``_register``).

Both :class:`~torchrl_drs.envs.pick_place.PickSingleObjectEnv` and
:class:`~torchrl_drs.envs.turn_faucet.TurnFaucetSetEnv` replace their ManiSkill parent's
``__init__`` (which reads ManiSkill's own model table) and then initialise as it does.
"""

from __future__ import annotations

from typing import Any


def init_base_env(
    env: Any,
    args: tuple[Any, ...],
    kwargs: dict[str, Any],
    *,
    robot_uids: str,
    reconfiguration_freq: int | None,
    num_envs: int,
) -> None:
    """``BaseEnv.__init__`` with the ManiSkill task's own reconfiguration default.

    ManiSkill's PickSingleYCB and TurnFaucet reconfigure (load a new model) on every
    reset with one scene and never with several, unless told otherwise.
    """
    from mani_skill.envs.sapien_env import BaseEnv

    if reconfiguration_freq is None:
        reconfiguration_freq = 1 if num_envs == 1 else 0
    BaseEnv.__init__(
        env,
        *args,
        robot_uids=robot_uids,
        reconfiguration_freq=reconfiguration_freq,
        num_envs=num_envs,
        **kwargs,
    )


def register_task(env_id: str, cls: type, name: str, max_episode_steps: int = 100) -> type:
    """Names ``cls`` and registers it with ManiSkill once (re-imports keep the first)."""
    from mani_skill.utils.registration import REGISTERED_ENVS, register_env

    cls.__name__ = cls.__qualname__ = name
    if env_id not in REGISTERED_ENVS:
        register_env(env_id, max_episode_steps=max_episode_steps)(cls)
    return cls
