"""Agents (the paper architectures) built from torchrl parts, and a config-driven builder."""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data import TensorSpec

from torchrl_drs.agents.dqn import DQNAgent
from torchrl_drs.agents.sac import SACAgent, TanhLogStd

__all__ = ["AGENTS", "DQNAgent", "SACAgent", "TanhLogStd", "make_agent"]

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
    algo: Any, observation_dim: int, action_spec: TensorSpec, device: str | torch.device = "cpu"
) -> SACAgent | DQNAgent:
    """Builds the agent an ``algo`` config names (``algo.name`` in :data:`AGENTS`).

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
    return cls(observation_dim, action_spec, device=device, **kwargs)
