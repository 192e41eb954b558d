"""Agents (the paper architectures) built from torchrl parts, and a config-driven builder."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec

from torchrl_drs.agents.dqn import DQNAgent
from torchrl_drs.agents.sac import SACAgent, TanhLogStd

__all__ = ["AGENTS", "Agent", "DQNAgent", "SACAgent", "TanhLogStd", "make_agent"]


@runtime_checkable
class Agent(Protocol):
    """What the trainer needs of an agent; :class:`SACAgent` and :class:`DQNAgent` satisfy it.

    An agent class is built as ``cls(observation_dim, action_spec, device=..., **kwargs)``
    (the env gives the first three at build time, the config the rest).

    Examples:
        >>> from torchrl.data import Bounded
        >>> isinstance(SACAgent(3, Bounded(-1.0, 1.0, shape=(2,)), hidden=8, depth=1), Agent)
        True
        >>> isinstance(object(), Agent)
        False
    """

    @property
    def policy(self) -> TensorDictModuleBase:
        """The acting module the collector and the evaluation call: exploratory under
        ``ExplorationType.RANDOM``, its deterministic choice under ``DETERMINISTIC``."""
        ...

    def update(self, batch: TensorDictBase) -> TensorDictBase:
        """One optimisation step on a replay sample; returns the detached loss entries
        (the trainer logs ``loss``, ``loss_actor``, ``loss_qvalue``, ``alpha``, ``entropy``,
        ``epsilon`` when present). Raises :class:`FloatingPointError` before stepping on a
        non-finite loss."""
        ...

    def set_env_steps(self, steps: int) -> None:
        """Sets the env-step counter of step-based schedules (e.g. epsilon); called every
        collector batch and on resume, so a resumed run continues the same schedule."""
        ...

    def checkpoint_components(self) -> dict[str, Any]:
        """Name -> stateful object (``state_dict`` / ``load_state_dict``) a run checkpoint
        must hold to continue the agent: networks, targets, optimizers, schedules."""
        ...


#: algo.name -> agent class, and the config keys each one takes.
AGENTS: dict[str, tuple[type, tuple[str, ...]]] = {
    "sac": (
        SACAgent,
        ("hidden", "depth", "gamma", "tau", "lr", "log_std_min", "log_std_max", "autocast"),
    ),
    "dqn": (
        DQNAgent,
        (
            "hidden",
            "depth",
            "gamma",
            "tau",
            "lr",
            "eps_init",
            "eps_end",
            "eps_steps",
            "loss_function",
        ),
    ),
}


def make_agent(
    algo: Any,
    observation_dim: int,
    action_spec: TensorSpec,
    device: str | torch.device = "cpu",
    total_steps: int | None = None,
) -> Agent:
    """Builds the agent an ``algo`` config names (``algo.name`` in :data:`AGENTS`).

    With ``total_steps``, ``algo.eps_fraction`` (when set and ``algo.eps_steps`` is
    null) gives ``eps_steps = eps_fraction * total_steps``.

    Examples:
        >>> from torchrl.data import Bounded
        >>> agent = make_agent({"name": "sac", "hidden": 8, "depth": 1}, 3, Bounded(-1.0, 1.0, shape=(2,)))
        >>> type(agent).__name__
        'SACAgent'
    """
    name = algo.get("name")
    if name not in AGENTS:
        raise ValueError(f"config key 'algo.name': expected one of {sorted(AGENTS)}, got {name!r}.")
    cls, keys = AGENTS[name]
    kwargs = {k: algo[k] for k in keys if algo.get(k) is not None}
    if (
        total_steps is not None
        and algo.get("eps_fraction") is not None
        and algo.get("eps_steps") is None
    ):
        kwargs["eps_steps"] = max(1, int(algo["eps_fraction"] * total_steps))
    return cls(observation_dim, action_spec, device=device, **kwargs)
