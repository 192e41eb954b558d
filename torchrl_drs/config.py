"""Checks of a composed run config: every error names the key, what was expected, the value and the fix."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from torchrl_drs.reward import FORMULATIONS

__all__ = [
    "LEARNED",
    "MOVED_KEYS",
    "ConfigError",
    "check_family",
    "check_overrides",
    "config_error",
    "env_reward_demos_error",
    "require_project_target",
    "validate_config",
]

#: Rewards that come from a learned discriminator (trained when phase=learn,
#: loaded from ``reward.checkpoint`` when phase=reuse).
LEARNED = ("drs", "sum_tanh", "gail_stages")


#: Keys of the flat ``algo`` layout -> where they are now (``conf/algo/_off_policy.yaml``):
#: the agent's constructor arguments, the collector's schedule, the replay buffer.
MOVED_KEYS: dict[str, str] = {
    "algo.num_envs": "algo.collector.num_envs",
    "algo.train_every": "algo.collector.train_every",
    "algo.learning_starts": "algo.collector.learning_starts",
    "algo.buffer_size": "algo.replay.buffer_size",
    "algo.batch_size": "algo.replay.batch_size",
    **{
        f"algo.{key}": f"algo.agent.{key}"
        for key in (
            "hidden",
            "depth",
            "gamma",
            "tau",
            "lr",
            "log_std_min",
            "log_std_max",
            "autocast",
            "eps_init",
            "eps_end",
            "eps_steps",
            "loss_function",
        )
    },
}

_ABSENT = object()


class ConfigError(ValueError):
    """A config value is wrong; the message names the key, the value and the fix.

    A ``ValueError``: :func:`validate_config` raises it before any training, and the
    console commands print its message.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> validate_config(OmegaConf.create({"phase": "evaluate", "total_steps": 1000}))
        Traceback (most recent call last):
        ...
        torchrl_drs.config.ConfigError: config key 'phase': expected 'learn' or 'reuse', got 'evaluate'.
        >>> issubclass(ConfigError, ValueError)
        True
    """


def config_error(key: str, value: Any, expected: str, fix: str = "") -> ConfigError:
    """The error for config key ``key``: what was expected, what it holds, how to fix it.

    Examples:
        >>> str(config_error("algo.utd", -1, "a positive number", "Try 0.5."))
        "config key 'algo.utd': expected a positive number, got -1. Try 0.5."
    """
    return ConfigError(f"config key {key!r}: expected {expected}, got {value!r}. {fix}".strip())


def env_reward_demos_error(cfg: DictConfig) -> ConfigError:
    """The error for ``demos`` that cannot carry the env's own reward into the agent's batches.

    With ``algo.demo_ratio`` and the env's own reward (``reward.formulation: null``) the
    demo rows carry the reward recorded with them, which only a ManiSkill ``.h5`` holds
    together with its reward mode.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"demos": "d.pt", "algo": {"demo_ratio": 0.5},
        ...     "reward": {"name": "dense", "env_reward_mode": "normalized_dense"}})
        >>> "--reward-mode normalized_dense" in str(env_reward_demos_error(cfg))
        True
    """
    mode = cfg.reward.get("env_reward_mode")
    return config_error(
        "demos",
        cfg.get("demos"),
        "a ManiSkill .h5 trajectory file recorded in the env's reward mode "
        f"({mode!r}), with the env's own reward (reward={cfg.reward.get('name')}, "
        f"reward.formulation: null) and algo.demo_ratio={cfg.algo.get('demo_ratio')}",
        "That reward is not recomputed at sample time, so the demo rows carry the one "
        "recorded with them. ManiSkill families: record them with drs-demos <family> ... "
        f"--reward-mode {mode} (the same seed records the same episodes). Families with "
        "their own demo writer (the point and locomotion tasks) record no reward mode: "
        "use a stage reward there (reward=sparse_stages is the env's sparse reward read "
        "from the stage; reward=drs), or set algo.demo_ratio=0.",
    )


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


def _moved_key_error(key: str, value: Any) -> ConfigError:
    new = MOVED_KEYS[key]
    return config_error(
        key,
        value,
        f"no value (the key moved to {new!r})",
        f"Set `{new}={value}` instead (conf/algo/ groups the keys by concern).",
    )


def check_overrides(overrides: Iterable[str]) -> None:
    """Refuses command-line overrides of a moved key (:data:`MOVED_KEYS`), naming its new key.

    Hydra refuses them too, since the key no longer exists, but without saying where it went.

    Examples:
        >>> check_overrides(["task=navigation_train", "algo.collector.num_envs=8"])
        >>> check_overrides(["algo.num_envs=8"])
        Traceback (most recent call last):
        ...
        torchrl_drs.config.ConfigError: config key 'algo.num_envs': expected no value (the key moved to 'algo.collector.num_envs'), got '8'. Set `algo.collector.num_envs=8` instead (conf/algo/ groups the keys by concern).
    """
    for override in overrides:
        if override.startswith("-") or "=" not in override:  # flags (-m, --cfg ...)
            continue
        key, value = override.split("=", 1)
        key = key.lstrip("+~")
        if key in MOVED_KEYS:
            raise _moved_key_error(key, value)


def _check_algo(cfg: DictConfig) -> None:
    """``algo``: the agent's target and numbers, the collector's schedule, the replay buffer."""
    for key in MOVED_KEYS:  # e.g. +algo.num_envs=8, or an algo config in the old flat layout
        value = OmegaConf.select(cfg, key, default=_ABSENT)
        if value is not _ABSENT:
            raise _moved_key_error(key, value)
    if cfg.algo.get("sized_for", "cpu") not in ("cpu", "gpu"):
        raise config_error("algo.sized_for", cfg.algo.get("sized_for"), "'cpu' or 'gpu'")
    for section in ("agent", "collector", "replay"):
        if not isinstance(cfg.algo.get(section), DictConfig):
            raise config_error(
                f"algo.{section}",
                cfg.algo.get(section),
                "a config section",
                "Start an algo config from conf/algo/_off_policy.yaml (defaults list).",
            )
    agent, collector = cfg.algo.agent, cfg.algo.collector
    require_project_target(
        "algo.agent._target_", agent.get("_target_"), "torchrl_drs.agents.SACAgent"
    )
    positive_ints = [
        "algo.collector.num_envs",
        "algo.collector.train_every",
        "algo.replay.batch_size",
        *(f"algo.agent.{k}" for k in ("hidden", "depth") if k in agent),
    ]
    for key in positive_ints:
        v = OmegaConf.select(cfg, key)
        if not isinstance(v, int) or v <= 0:
            raise config_error(key, v, "a positive integer")
    if collector.train_every % collector.num_envs:
        raise config_error(
            "algo.collector.train_every",
            collector.train_every,
            f"a multiple of algo.collector.num_envs={collector.num_envs}",
            "Each training round collects the same number of steps from every env.",
        )
    positive = ["algo.utd", *(f"algo.agent.{k}" for k in ("gamma", "tau", "lr") if k in agent)]
    for key in positive:
        v = OmegaConf.select(cfg, key)
        if not isinstance(v, (int, float)) or v <= 0:
            raise config_error(key, v, "a positive number")
    v = collector.get("learning_starts")
    if not isinstance(v, int) or v < 0:
        raise config_error("algo.collector.learning_starts", v, "an integer >= 0")
    v = cfg.algo.get("demo_ratio", 0.0)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1:
        raise config_error(
            "algo.demo_ratio",
            v,
            "a number in [0, 1): the share of each batch drawn from the demos",
            "0 (the default, the paper's DrS) trains the agent on its own transitions only; "
            "RLPD uses 0.5.",
        )
    if v and not cfg.get("demos"):
        raise config_error(
            "demos",
            cfg.get("demos"),
            f"a demo file, since algo.demo_ratio={v}",
            "Pass demos=<file> (drs-demos writes them) or set algo.demo_ratio=0.",
        )
    if v and cfg.reward.get("formulation") is None and not str(cfg.get("demos")).endswith(".h5"):
        raise env_reward_demos_error(cfg)
    v = cfg.algo.get("eps_fraction")
    if v is not None and (not isinstance(v, (int, float)) or not 0 < v <= 1):
        raise config_error(
            "algo.eps_fraction", v, "a number in (0, 1] or null", "Or set algo.agent.eps_steps."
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
    check_family(cfg)  # first: the task config's ${family:...} values resolve through it
    missing = OmegaConf.missing_keys(cfg)
    if missing:
        key = sorted(missing)[0]
        raise config_error(
            key, "???", "a value", f"Set it, e.g. `{key}=...` (missing: {sorted(missing)})."
        )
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
    _check_algo(cfg)
    reward = cfg.reward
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
    if formulation == "gail_stages":
        _check_gail(cfg)
    if isinstance(reward.get("disc"), DictConfig):
        _check_disc(reward.disc)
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
    for key in ("every", "episodes"):
        v = cfg.eval.get(key)
        if not isinstance(v, int) or v < 0:
            raise config_error(f"eval.{key}", v, "an integer >= 0 (0 disables evaluation)")
    v = cfg.checkpoint.get("every")
    if not isinstance(v, int) or v <= 0:
        raise config_error(
            "checkpoint.every", v, "a positive integer (env steps between checkpoints)"
        )
    if not _has_env_factory(cfg):  # else the family's own (registered) code builds the env
        require_project_target(
            "task.env._target_", cfg.task.env.get("_target_"), "torchrl_drs.envs.ManiSkillEnv"
        )


def _check_disc(disc: DictConfig) -> None:
    """``reward.disc``: the discriminator's step sizes and schedule (the keys a config sets)."""
    for key, fix in (
        ("batch_size", "conf/reward/disc/default.yaml sets 1024 (the reference's default)."),
        (
            "every",
            "1 (the default, the paper's) steps the discriminator after every agent update; "
            "n steps it after every n-th (the reference's --disc-frequency).",
        ),
        ("min_episodes", "conf/reward/disc/default.yaml sets 20."),
    ):
        v = disc.get(key, 1)
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise config_error(f"reward.disc.{key}", v, "a positive integer", fix)
    v = disc.get("lr", 1.0)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v <= 0:
        raise config_error("reward.disc.lr", v, "a positive number", "The paper's is 3e-4.")
    v = disc.get("threshold", 0.5)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
        raise config_error(
            "reward.disc.threshold",
            v,
            "a share of episodes in [0, 1] (head early stop: a head stops once more pass its stage)",
            "The reference's disc_th is 0.95; 1 never stops a head.",
        )


def _check_gail(cfg: DictConfig) -> None:
    """``reward=gail_stages``: a weight ``>= 0``, stage indicators on, and demos when learning."""
    weight = cfg.reward.get("weight")
    if isinstance(weight, bool) or not isinstance(weight, (int, float)) or weight < 0:
        raise config_error(
            "reward.weight",
            weight,
            "a number >= 0 (w in r = k + w * -log(1 - D(s')))",
            "conf/reward/gail_stages.yaml sets 0.1.",
        )
    if cfg.reward.get("one_stage", False):
        raise config_error(
            "reward.one_stage",
            True,
            "false for reward=gail_stages (the baseline is GAIL *with* stage indicators)",
            "For DrS without stage indicators use reward=one_stage.",
        )
    if cfg.phase == "learn" and not cfg.get("demos"):
        raise config_error(
            "demos",
            cfg.get("demos"),
            "a demo file: the GAIL discriminator's positives are the demos' states",
            "Pass demos=/path/to/demos (the same file a DrS learning run takes).",
        )


def _has_env_factory(cfg: DictConfig) -> bool:
    from torchrl_drs.envs.family import get_family

    name = cfg.task.get("family")
    return name is not None and get_family(name).env_factory is not None


def check_family(cfg: DictConfig) -> None:
    """The task config agrees with its declared family (stages, success key, model set).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"task": {"name": "t", "family": "point_pick_place",
        ...     "indicators": {"grasped": "is_grasped"}, "env": {}}})
        >>> check_family(cfg)
        Traceback (most recent call last):
        ...
        torchrl_drs.config.ConfigError: config key 'task.indicators': expected {'grasped': 'is_grasped', 'placed': 'is_placed'} (task family 'point_pick_place'), ...
    """
    from torchrl_drs.envs.family import get_family

    if not isinstance(cfg.get("task"), Mapping):
        return
    name = cfg.task.get("family")
    if name is None:
        return  # a task of the user's own, described by the config alone
    try:
        family = get_family(name)
    except KeyError as err:
        raise config_error(
            "task.family", name, "a registered task family", str(err.args[0])
        ) from None
    for key, want in (
        ("indicators", dict(family.indicators)),
        ("success_key", family.success_key),
    ):
        got = cfg.task.get(key)
        got = dict(got) if isinstance(got, Mapping) else got
        if got is not None and got != want:
            raise config_error(
                f"task.{key}",
                got,
                f"{want!r} (task family {name!r})",
                "The stage design belongs to the family: change it in the family's module, "
                f"or drop task.{key} to use the family's.",
            )
    option = family.asset_option
    env = cfg.task.get("env") or {}
    objects = env.get("objects")
    if objects is not None and option != "objects":
        raise config_error(
            "objects",
            objects,
            "no object set: this task has a fixed scene",
            f"objects= applies to task families with an object set; drop it for task={cfg.task.name}.",
        )
    if (
        option is not None
        and env.get(option) is not None
        and env.get(option) not in family.asset_choices
    ):
        raise config_error(
            f"task.env.{option}",
            env.get(option),
            f"one of {list(family.asset_choices)} (task family {name!r})",
        )
