"""Agents (the paper architectures) built from torchrl parts, their interface, and the config builder."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import TensorSpec

from torchrl_drs.agents.dqn import DQNAgent
from torchrl_drs.agents.loading import load_agent
from torchrl_drs.agents.sac import SACAgent, TanhLogStd
from torchrl_drs.agents.sac_loss import DirectSACLoss

__all__ = [
    "Agent",
    "DQNAgent",
    "DirectSACLoss",
    "SACAgent",
    "TanhLogStd",
    "load_agent",
    "make_agent",
]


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
        ``epsilon`` when present). Never steps on a non-finite loss: either raises
        :class:`FloatingPointError` at once (:class:`DQNAgent`; :class:`SACAgent` on the
        CPU) or skips the step on the device and reports it from ``check_finite()``
        (:class:`SACAgent` on an accelerator)."""
        ...

    def set_env_steps(self, steps: int) -> None:
        """Sets the env-step counter of step-based schedules (e.g. epsilon); called every
        collector batch and on resume, so a resumed run continues the same schedule."""
        ...

    def checkpoint_components(self) -> dict[str, Any]:
        """Name -> stateful object (``state_dict`` / ``load_state_dict``) a run checkpoint
        must hold to continue the agent: networks, targets, optimizers, schedules."""
        ...


def make_agent(
    algo: Any,
    observation_dim: int,
    action_spec: TensorSpec,
    device: str | torch.device = "cpu",
    total_steps: int | None = None,
) -> Agent:
    """Instantiates the agent ``algo.agent`` names (its ``_target_``) for an env, on ``device``.

    ``hydra.utils.instantiate`` builds ``algo.agent`` with the env's
    ``observation_dim`` and ``action_spec`` and the ``device`` added; entries set to
    null are left to the class's defaults. Only ``torchrl_drs.`` targets are built.
    With ``total_steps``, ``algo.eps_fraction`` (when set and ``algo.agent.eps_steps``
    is null) gives ``eps_steps = max(1, eps_fraction * total_steps)``.

    Examples:
        >>> from torchrl.data import Bounded, OneHot
        >>> sac = {"agent": {"_target_": "torchrl_drs.agents.SACAgent", "hidden": 8, "depth": 1}}
        >>> type(make_agent(sac, 3, Bounded(-1.0, 1.0, shape=(2,)))).__name__
        'SACAgent'
        >>> dqn = {"agent": {"_target_": "torchrl_drs.agents.DQNAgent", "eps_steps": None},
        ...     "eps_fraction": 0.3}
        >>> make_agent(dqn, 3, OneHot(5), total_steps=1000).eps_steps
        300
    """
    from hydra.utils import instantiate

    from torchrl_drs.config import require_project_target

    spec = algo["agent"]
    require_project_target(
        "algo.agent._target_", spec.get("_target_"), "torchrl_drs.agents.SACAgent"
    )
    kwargs = {k: v for k, v in spec.items() if v is not None}
    eps_fraction = algo.get("eps_fraction")
    if total_steps is not None and eps_fraction is not None and spec.get("eps_steps") is None:
        kwargs["eps_steps"] = max(1, int(eps_fraction * total_steps))
    build = instantiate(kwargs, _partial_=True)  # the env's objects are no config values
    agent = build(observation_dim=observation_dim, action_spec=action_spec, device=device)
    if not isinstance(agent, Agent):
        raise TypeError(
            f"algo.agent._target_={spec['_target_']!r} built a {type(agent).__name__}, which "
            "lacks the torchrl_drs.agents.Agent interface (policy, update, set_env_steps, "
            "checkpoint_components)."
        )
    return agent
