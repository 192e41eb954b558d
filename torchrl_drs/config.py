"""Checks of a composed run config: every error names the key, what was expected, the value and the fix."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from torchrl_drs.reward import FORMULATIONS

__all__ = ["LEARNED", "ConfigError", "config_error", "require_project_target", "validate_config"]

#: Rewards that come from a learned discriminator (trained when phase=learn,
#: loaded from ``reward.checkpoint`` when phase=reuse).
LEARNED = ("drs", "sum_tanh")


class ConfigError(ValueError):
    """A config value is wrong; the message names the key, the value and the fix."""


def config_error(key: str, value: Any, expected: str, fix: str = "") -> ConfigError:
    """The error for config key ``key``: what was expected, what it holds, how to fix it.

    Examples:
        >>> str(config_error("algo.utd", -1, "a positive number", "Try 0.5."))
        "config key 'algo.utd': expected a positive number, got -1. Try 0.5."
    """
    return ConfigError(f"config key {key!r}: expected {expected}, got {value!r}. {fix}".strip())


def require_project_target(key: str, target: Any, example: str) -> None:
    """Refuses a ``_target_`` outside the ``torchrl_drs.`` package (configs may name no other callable).

    Examples:
        >>> require_project_target("task.env._target_", "os.system", "torchrl_drs.envs.ManiSkillEnv")
        Traceback (most recent call last):
        ...
        torchrl_drs.config.ConfigError: config key 'task.env._target_': expected a torchrl_drs class (e.g. torchrl_drs.envs.ManiSkillEnv), got 'os.system'. Only the project's own classes are instantiated from configs.
    """
    if not str(target or "").startswith("torchrl_drs."):
        raise config_error(
            key,
            str(target or ""),
            f"a torchrl_drs class (e.g. {example})",
            "Only the project's own classes are instantiated from configs.",
        )


def validate_config(cfg: DictConfig) -> None:
    """Fails before any training on a config that cannot work, naming the key.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"phase": "learn", "total_steps": -1})
        >>> validate_config(cfg)
        Traceback (most recent call last):
        ...
        torchrl_drs.config.ConfigError: config key 'total_steps': expected a positive integer, got -1.
    """
    if cfg.get("phase") not in ("learn", "reuse"):
        raise config_error("phase", cfg.get("phase"), "'learn' or 'reuse'")
    for key in ("total_steps",):
        v = cfg.get(key)
        if not isinstance(v, int) or v <= 0:
            raise config_error(key, v, "a positive integer")
    for key in ("task", "algo", "reward", "eval", "checkpoint"):
        if cfg.get(key) is None:
            raise config_error(
                key, None, "a config group", f"Pick one, e.g. `{key}=...` (see conf/{key}/)."
            )
    algo, reward = cfg.algo, cfg.reward
    for key in ("num_envs", "batch_size", "train_every", "hidden", "depth"):
        v = algo.get(key)
        if not isinstance(v, int) or v <= 0:
            raise config_error(f"algo.{key}", v, "a positive integer")
    if algo.train_every % algo.num_envs:
        raise config_error(
            "algo.train_every",
            algo.train_every,
            f"a multiple of algo.num_envs={algo.num_envs}",
            "Each training round collects the same number of steps from every env.",
        )
    for key in ("utd", "gamma", "tau", "lr"):
        v = algo.get(key)
        if not isinstance(v, (int, float)) or v <= 0:
            raise config_error(f"algo.{key}", v, "a positive number")
    if not isinstance(algo.get("learning_starts"), int) or algo.learning_starts < 0:
        raise config_error("algo.learning_starts", algo.get("learning_starts"), "an integer >= 0")
    formulation = reward.get("formulation")
    if formulation is not None and formulation not in FORMULATIONS:
        raise config_error(
            "reward.formulation",
            formulation,
            f"one of {list(FORMULATIONS)} or null (the env's reward)",
        )
    if reward.get("env_reward_mode") not in ("sparse", "dense", "normalized_dense"):
        raise config_error(
            "reward.env_reward_mode",
            reward.get("env_reward_mode"),
            "'sparse', 'dense' or 'normalized_dense'",
        )
    if cfg.phase == "reuse" and formulation in LEARNED and not reward.get("checkpoint"):
        raise config_error(
            "reward.checkpoint",
            reward.get("checkpoint"),
            "the path of a reward.pt written by drs-learn",
            "Run drs-learn first, then `drs-reuse reward.checkpoint=/path/to/reward.pt`.",
        )
    if cfg.phase == "reuse" and reward.get("checkpoint") and not Path(reward.checkpoint).is_file():
        raise config_error("reward.checkpoint", reward.checkpoint, "an existing file")
    if cfg.get("demos") and not Path(cfg.demos).is_file():
        raise config_error(
            "demos",
            cfg.demos,
            "an existing demo file (.pkl of the reference format, ManiSkill .h5 "
            "trajectory, or .pt TensorDict)",
        )
    if (
        cfg.task.env.get("objects") is not None
        and cfg.task.env.get("env_id") != "PickSingleObject-v1"
    ):
        raise config_error(
            "objects",
            cfg.task.env.objects,
            "no object set: this task has a fixed scene",
            f"objects= applies to the pick_place_* tasks only; drop it for task={cfg.task.name}.",
        )
    for key in ("every", "episodes"):
        v = cfg.eval.get(key)
        if not isinstance(v, int) or v < 0:
            raise config_error(f"eval.{key}", v, "an integer >= 0 (0 disables evaluation)")
    v = cfg.checkpoint.get("every")
    if not isinstance(v, int) or v <= 0:
        raise config_error(
            "checkpoint.every", v, "a positive integer (env steps between checkpoints)"
        )
    require_project_target(
        "task.env._target_", cfg.task.env.get("_target_"), "torchrl_drs.envs.ManiSkillEnv"
    )
