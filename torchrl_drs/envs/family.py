"""Task families, declared once: the registry every config, command, check and test reads.

A *task family* is what DrS learns one reward for: the tasks that share an
observation layout and a stage design (e.g. pick-and-place over many objects).
:class:`TaskFamily` holds everything about a family that is not the simulator
itself: which env it is, its stage indicators in stage order, its success key,
its horizon, the option that picks its model set (objects, faucets, cabinets) and
its scripted demonstrator. Each family module declares one, next to its env class,
and registers it with :func:`register_family`; the task configs read it through
the ``${family:<field>}`` resolver, and ``drs-demos``, the trainer's checks, the
tests and the benchmarks through :func:`get_family`.

Family modules are found by name: :func:`get_family` imports
``<package>.<name>`` for each package of :data:`FAMILY_PACKAGES` (then the modules
that installed packages declare under the :data:`ENTRY_POINT_GROUP` entry points)
until one registers a family of that name, so a family's heavy imports (ManiSkill,
SAPIEN) happen only when it is used. A family of your own is registered by your own
code (``register_family(TaskFamily(...))``) or declared by your installed package's
entry point: config strings never name modules to import.

Examples:
    >>> fam = get_family("point_pick_place")
    >>> fam.stage_names, fam.n_stages, fam.success_key
    (['grasped', 'placed', 'success'], 3, 'success')
    >>> "point_pick_place" in family_names()
    True
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

__all__ = [
    "ENTRY_POINT_GROUP",
    "FAMILY_PACKAGES",
    "TaskFamily",
    "family_names",
    "get_family",
    "register_family",
    "register_resolver",
    "resolve_family_field",
]

#: Packages whose modules declare task families, one module per family, named as it.
FAMILY_PACKAGES: tuple[str, ...] = (
    "torchrl_drs.envs.toy",
    "torchrl_drs.envs.maniskill.tasks",
    "torchrl_drs.envs.locomotion",
)

_REGISTRY: dict[str, TaskFamily] = {}


@dataclass(frozen=True)
class TaskFamily:
    """One multi-stage task family: env, stage design and demonstrator, in one place.

    Args:
        name (str): the family's name (``task.family`` in configs, ``drs-demos NAME``).
        indicators (Mapping[str, str]): stage name -> the env's boolean info key, in
            stage order (the K-1 stage indicators; success is the last stage).
        success_key (str): the env's success key. Defaults to ``"success"``.
        horizon (int): episode length (time limit) in env steps. Defaults to ``100``.
        env_target (str): the class the task configs instantiate
            (``task.env._target_``). Defaults to :class:`~torchrl_drs.envs.ManiSkillEnv`.
        env_factory (Callable, optional): for a family registered by your own code:
            builds its env, called as ``env_factory(num_envs=, seed=, reward_mode=,
            [device=], **task.env options)``; the trainer then uses it instead of
            ``task.env._target_`` (configs instantiate only this package's classes, so
            an env class of yours comes in through code, not through a config string).
        env_id (str, optional): the ManiSkill3 env id (``None`` for pure-torch envs).
        control_mode (str, optional): the ManiSkill robot control mode.
        split_option (str, optional): the env keyword that selects training or test tasks.
            Defaults to ``"split"``; ``None`` for an env with no such keyword (one split).
        splits (Mapping[str, str]): ``"train"`` / ``"test"`` -> its value.
        asset_option (str, optional): the env keyword choosing the model set
            (e.g. ``"objects"``).
        asset_choices (tuple[str, ...]): its accepted values (the first is the default).
        scripted_policy (Callable, optional): a ManiSkill family's scripted
            demonstrator, ``(unwrapped_env, phase) -> (action [1, A], next_phase)``
            (see :func:`torchrl_drs.demos.record_scripted_demos`).
        demo_writer (Callable, optional): a family's own demo writer
            ``(num, out, *, split, seed, max_attempts, verbose, **env_kwargs) -> stats``,
            for families whose demos are not ManiSkill trajectories.
        agent_demo_writer (Callable, optional): a non-ManiSkill family's writer of a
            trained agent's demos, ``(policy, num, out, *, seed, max_attempts, verbose,
            **env_kwargs) -> stats`` (``make_demos(agent=...)``, ``drs-demos --agent``).
        demo_assets (tuple[str, ...], optional): the model sets the scripted
            demonstrator works on (``None``: all of them).
        demo_count (int): how many demos the paper used. Defaults to ``100``.
        demo_attempts (tuple[int, int]): ``(a, b)``: a scripted recording gives up after
            ``a * num + b`` episodes. Defaults to ``(3, 10)``.
        description (str): one line for ``--help`` listings.

    Examples:
        >>> fam = TaskFamily("toy", {"reached": "is_reached"}, horizon=20, env_target="my.Env")
        >>> fam.stage_names, fam.info_keys
        (['reached', 'success'], ('is_reached', 'success'))
        >>> fam.check_info_keys(["is_reached"])
        Traceback (most recent call last):
        ...
        KeyError: "task family 'toy': the env's info has no 'success' ..."
    """

    name: str
    indicators: Mapping[str, str]
    success_key: str = "success"
    horizon: int = 100
    env_target: str = "torchrl_drs.envs.ManiSkillEnv"
    env_factory: Callable[..., Any] | None = None
    env_id: str | None = None
    control_mode: str | None = None
    split_option: str | None = "split"
    splits: Mapping[str, str] = field(
        default_factory=lambda: MappingProxyType({"train": "train", "test": "test"})
    )
    asset_option: str | None = None
    asset_choices: tuple[str, ...] = ()
    scripted_policy: Callable[..., Any] | None = None
    demo_writer: Callable[..., dict[str, float]] | None = None
    agent_demo_writer: Callable[..., dict[str, float]] | None = None
    demo_assets: tuple[str, ...] | None = None
    demo_count: int = 100
    demo_attempts: tuple[int, int] = (3, 10)
    description: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "indicators", MappingProxyType(dict(self.indicators)))
        object.__setattr__(self, "splits", MappingProxyType(dict(self.splits)))
        if self.success_key in self.indicators.values():
            raise ValueError(
                f"task family {self.name!r}: success key {self.success_key!r} is also a stage "
                "indicator; success is always the last stage, list only the K-1 before it."
            )

    @property
    def stage_names(self) -> list[str]:
        """The K stage names in order, ``success`` last."""
        return [*self.indicators, "success"]

    @property
    def n_stages(self) -> int:
        """K: the number of stages (indicators + success)."""
        return len(self.indicators) + 1

    @property
    def info_keys(self) -> tuple[str, ...]:
        """The env info keys the stages read, in stage order (success last)."""
        return (*self.indicators.values(), self.success_key)

    def check_info_keys(self, keys: Any) -> None:
        """Raises a clear ``KeyError`` if the env's info lacks a key the stages read."""
        have = set(keys)
        for key in self.info_keys:
            if key not in have:
                raise KeyError(
                    f"task family {self.name!r}: the env's info has no {key!r} "
                    f"(the family reads {list(self.info_keys)}; the env has {sorted(have)}). "
                    "Fix: the family's indicators must name the env's own info keys."
                )

    def make_demos(
        self,
        num: int | None,
        out: str | Path,
        *,
        split: str = "train",
        seed: int = 0,
        max_attempts: int | None = None,
        verbose: bool = True,
        action_noise: float = 0.0,
        stratify: bool = False,
        allow_missing_models: bool = True,
        agent: str | Path | None = None,
        reward_mode: str = "sparse",
        **env_kwargs: Any,
    ) -> dict[str, Any]:
        """Writes ``num`` (default :attr:`demo_count`) successful scripted demos to ``out``.

        ManiSkill families record :attr:`scripted_policy` with ManiSkill's own
        ``RecordEpisode`` (``.h5`` + ``.json``, stage indicators stored beside each
        trajectory); families with a :attr:`demo_writer` use it. ``env_kwargs`` go to
        the env (e.g. ``objects="generated"``); ``action_noise``, ``stratify`` and
        ``allow_missing_models`` to :func:`~torchrl_drs.demos.record_scripted_demos`
        (ManiSkill families), and ``reward_mode``: the reward the file records (for
        runs on the env's own reward with ``algo.demo_ratio``). ``agent``: a run
        directory whose trained agent (:func:`~torchrl_drs.agents.load_agent`)
        demonstrates instead of the script (:class:`~torchrl_drs.demos.AgentDemonstrator`;
        the paper's demos came from RL agents), its run's task being of this family.

        Returns:
            ``{"demos", "attempts", "success_rate", "seconds", "steps_per_demo"}``.

        Examples:
            >>> import tempfile
            >>> stats = get_family("point_pick_place").make_demos(
            ...     4, tempfile.mkdtemp() + "/d.pt", verbose=False)
            >>> stats["demos"]
            4
        """
        num = self.demo_count if num is None else int(num)
        if split not in self.splits:
            raise ValueError(
                f"split must be one of {list(self.splits)} for task family {self.name!r}, "
                f"got {split!r}."
            )
        if self.asset_option is not None and self.asset_option in env_kwargs:
            value = env_kwargs[self.asset_option]
            self.check_asset(value)
            if self.demo_assets is not None and value not in self.demo_assets:
                raise ValueError(
                    f"{self.name} demos: the scripted policy needs {' or '.join(self.demo_assets)} "
                    f"{self.asset_option} (it reads each design), got {self.asset_option}={value!r}."
                )
        if self.split_option is not None:
            env_kwargs[self.split_option] = self.splits[split]
        common = dict(seed=seed, max_attempts=max_attempts, verbose=verbose)
        own_writer = self.demo_writer is not None or (
            agent is not None and self.agent_demo_writer is not None
        )
        if own_writer and (
            action_noise or stratify or not allow_missing_models or reward_mode != "sparse"
        ):
            raise ValueError(
                f"task family {self.name!r} writes its demos with its own writer, which "
                "has no action_noise / stratify / allow_missing_models / reward_mode (got "
                f"{action_noise=}, {stratify=}, {allow_missing_models=}, {reward_mode=}). "
                "Fix: leave them at their defaults."
            )
        if agent is not None and self.agent_demo_writer is not None:
            trained = self._trained(agent)[0]
            return self.agent_demo_writer(trained.policy, num, out, **common, **env_kwargs)
        if self.demo_writer is not None:
            if agent is not None:
                raise ValueError(
                    f"task family {self.name!r} writes its demos with its own writer, which "
                    "cannot record an agent (agent= is for the ManiSkill families)."
                )
            return self.demo_writer(num, out, **common, **env_kwargs)
        policy: Any = self.scripted_policy
        source = dict(source_type="scripted")
        if policy is not None:
            source["source_desc"] = f"{policy.__module__}.{policy.__qualname__}"
        if agent is not None:
            from torchrl_drs.demos import AgentDemonstrator

            trained, run_cfg = self._trained(agent)
            mode = run_cfg.task.get("env", {}).get("control_mode", self.control_mode)
            if mode != self.control_mode:
                raise ValueError(
                    f"agent={str(agent)!r}: that run's agent acts in control_mode={mode!r}, the "
                    f"demos are recorded in {self.control_mode!r}. Fix: a run with the "
                    "family's control mode."
                )
            from torchrl_drs.stages import StageIndicatorTransform

            stages = StageIndicatorTransform(dict(self.indicators), success_key=self.success_key)
            policy = AgentDemonstrator(trained.policy, stages)
            source = dict(source_type="rl", source_desc=f"agent of {agent}")
        if policy is None or self.env_id is None:
            raise ValueError(
                f"task family {self.name!r} has no scripted demonstrator: record demos with "
                "your own policy (torchrl_drs.demos.record_scripted_demos) or pass demos=<file>."
            )
        from torchrl_drs.demos import record_scripted_demos

        common.update(
            action_noise=action_noise,
            stratify=stratify,
            allow_missing_models=allow_missing_models,
            reward_mode=reward_mode,
        )

        if max_attempts is None:
            max_attempts = self.demo_attempts[0] * num + self.demo_attempts[1]
        common["max_attempts"] = max_attempts
        return record_scripted_demos(
            self.env_id,
            policy,
            num,
            out,
            control_mode=self.control_mode,
            info_keys=self.info_keys,
            max_episode_steps=self.horizon,
            **source,
            **common,
            **env_kwargs,
        )

    def _trained(self, agent: str | Path) -> tuple[Any, Any]:
        """The agent of run ``agent`` (:func:`~torchrl_drs.agents.load_agent`), trained on this family."""
        from torchrl_drs.agents import load_agent

        trained, run_cfg = load_agent(agent)
        if run_cfg.task.get("family") != self.name:
            raise ValueError(
                f"agent={str(agent)!r}: that run trained on task family "
                f"{run_cfg.task.get('family')!r}, not {self.name!r}. Fix: pass a run of "
                f"a {self.name} task."
            )
        return trained, run_cfg

    def check_asset(self, value: Any) -> None:
        """Raises a clear ``ValueError`` for a model set this family does not have."""
        if self.asset_option is None:
            raise ValueError(f"task family {self.name!r} has no model-set option.")
        if value not in self.asset_choices:
            raise ValueError(
                f"{self.asset_option}: expected one of {list(self.asset_choices)} for task "
                f"family {self.name!r}, got {value!r}."
            )


def register_family(family: TaskFamily, *, replace: bool = False) -> TaskFamily:
    """Adds ``family`` to the registry (a second family of the same name is an error).

    Examples:
        >>> fam = register_family(TaskFamily("doc_toy", {}, env_target="my.Env"), replace=True)
        >>> get_family("doc_toy") is fam
        True
    """
    old = _REGISTRY.get(family.name)
    if old is not None and old != family and not replace:
        raise ValueError(
            f"task family {family.name!r} is already registered (by {old.env_target}); pass "
            "replace=True to redefine it."
        )
    _REGISTRY[family.name] = family
    return family


#: Entry-point group through which an installed package of your own declares families
#: (``name = "your_package.your_module"``; the module registers a family of that name).
ENTRY_POINT_GROUP = "torchrl_drs.families"


def _module_names() -> dict[str, str]:
    """Family name -> module path: every public module of :data:`FAMILY_PACKAGES`, then
    the installed packages' :data:`ENTRY_POINT_GROUP` entry points."""
    from importlib.metadata import entry_points

    out: dict[str, str] = {}
    for package in FAMILY_PACKAGES:
        spec = importlib.util.find_spec(package)
        if spec is None or spec.submodule_search_locations is None:
            continue
        for info in pkgutil.iter_modules(spec.submodule_search_locations):
            if not info.name.startswith("_"):
                out.setdefault(info.name, f"{package}.{info.name}")
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        out.setdefault(ep.name, ep.value.split(":", 1)[0])
    return out


def family_names() -> list[str]:
    """Every family that :func:`get_family` can return, without importing any of them.

    Examples:
        >>> names = family_names()
        >>> {"navigation", "pick_place", "point_pick_place", "turn_faucet"} <= set(names)
        True
        >>> names == sorted(names)
        True
    """
    return sorted({*_REGISTRY, *_module_names()})


def get_family(name: str) -> TaskFamily:
    """The registered family ``name``, importing its module on first use.

    Examples:
        >>> get_family("navigation").splits["test"]
        'B'
        >>> get_family("pick_plase")
        Traceback (most recent call last):
        ...
        KeyError: "unknown task family 'pick_plase'. ...
    """
    if not isinstance(name, str):
        raise TypeError(f"task family name must be a string, got {type(name).__name__}.")
    if name not in _REGISTRY:
        module = _module_names().get(name)
        if module is not None:
            importlib.import_module(module)
    if name not in _REGISTRY:
        import difflib

        names = family_names()
        close = difflib.get_close_matches(name, names, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise KeyError(
            f"unknown task family {name!r}.{hint} Known: {names}. Fix: set task.family to one "
            "of them, or register yours with torchrl_drs.envs.register_family(TaskFamily(...)) "
            "before training."
        )
    return _REGISTRY[name]


def resolve_family_field(name: str, field_name: str) -> Any:
    """``${family:<field>}`` in a task config: a field of the config's ``task.family``.

    Registered as the OmegaConf resolver ``family`` when :mod:`torchrl_drs` is
    imported; mappings come back as plain dicts, tuples as lists.

    Examples:
        >>> resolve_family_field("point_pick_place", "horizon")
        100
    """
    value = getattr(get_family(name), field_name)
    if isinstance(value, Mapping):
        return dict(value)
    if isinstance(value, tuple):
        return list(value)
    return value


def _family_resolver(field_name: str, *, _parent_: Any) -> Any:
    # the nearest enclosing node with a string ``family`` key (the task node)
    node = _parent_
    while node is not None:
        name = node.get("family") if hasattr(node, "get") else None
        if isinstance(name, str):
            return resolve_family_field(name, field_name)
        node = node._get_parent()
    raise ValueError(
        f"${{family:{field_name}}}: no enclosing config node sets `family` (the task family "
        "name). Fix: add `family: <name>` to the task config."
    )


def _device_resolver(on_cpu: Any, on_gpu: Any, *, _root_: Any) -> Any:
    device = str(_root_.get("device") or "cpu") if hasattr(_root_, "get") else "cpu"
    return on_gpu if device.startswith("cuda") else on_cpu


def register_resolver() -> None:
    """Registers the OmegaConf resolvers of the task configs (done on ``import torchrl_drs``).

    ``${family:<field>}`` reads a field of the family named by the nearest enclosing
    ``family`` key; ``${by_device:<cpu value>,<gpu value>}`` picks by the run's
    ``device`` (``cuda...``: the second), for options that differ between ManiSkill's
    CPU and GPU simulation (``reconfiguration_freq``: a CPU env reconfigures on its
    own resets, a GPU env only on full ones).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> register_resolver()
        >>> cfg = OmegaConf.create({"task": {"family": "point_pick_place",
        ...     "horizon": "${family:horizon}", "indicators": "${family:indicators}"}})
        >>> cfg.task.horizon, dict(cfg.task.indicators)
        (100, {'grasped': 'is_grasped', 'placed': 'is_placed'})
        >>> OmegaConf.create({"device": "cuda", "f": "${by_device:4,0}"}).f
        0
    """
    from omegaconf import OmegaConf

    OmegaConf.register_new_resolver("family", _family_resolver, replace=True)
    OmegaConf.register_new_resolver("by_device", _device_resolver, replace=True)
