"""DQN for discrete tasks (the navigation domain), built from torchrl parts."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_drs.agents.target_update import ForeachSoftUpdate
from torchrl_drs.optim import DirectAdam

__all__ = ["DQNAgent"]


class DQNAgent(nn.Module):
    """DQN: an MLP Q-network, a soft-updated target network and epsilon-greedy exploration.

    Built from torchrl's :class:`~torchrl.modules.QValueActor`,
    :class:`~torchrl.modules.EGreedyModule`, :class:`~torchrl.objectives.DQNLoss`
    and :class:`~torchrl.objectives.SoftUpdate` (as
    :class:`~torchrl_drs.agents.target_update.ForeachSoftUpdate`). Epsilon decays linearly from
    ``eps_init`` to ``eps_end`` over ``eps_steps`` env steps; :meth:`set_env_steps`
    sets it from the step counter directly (``EGreedyModule.step`` loops once per
    frame in Python), so a resumed run continues the same schedule.

    Args:
        observation_dim (int): observation size.
        action_spec (TensorSpec): the env's (unbatched) one-hot or categorical action spec.
        hidden (int): hidden width. Defaults to ``256``.
        depth (int): number of hidden layers. Defaults to ``2``.
        gamma (float): discount. Defaults to ``0.99``.
        tau (float): target smoothing. Defaults to ``0.005``.
        lr (float): Adam learning rate. Defaults to ``1e-3``.
        eps_init, eps_end (float): exploration schedule ends. Defaults to ``1.0, 0.05``.
        eps_steps (int): env steps of the linear decay. Defaults to ``100_000``.
        loss_function (str): ``"l2"`` (default) or ``"smooth_l1"``. The DrS reward's
            constant offset makes Q-values large and negative; a prototype stalled with
            the Huber loss (docs/findings.md §1), hence squared error.
        device: where the networks live.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> agent = DQNAgent(3, OneHot(5), hidden=16, depth=1, eps_steps=10)
        >>> agent.set_env_steps(5); round(float(agent.exploration.eps), 3)
        0.525
        >>> td = agent.policy(TensorDict(observation=torch.zeros(4, 3), batch_size=[4]))
        >>> td["action"].shape
        torch.Size([4, 5])
    """

    def __init__(
        self,
        observation_dim: int,
        action_spec: TensorSpec,
        *,
        hidden: int = 256,
        depth: int = 2,
        gamma: float = 0.99,
        tau: float = 0.005,
        lr: float = 1e-3,
        eps_init: float = 1.0,
        eps_end: float = 0.05,
        eps_steps: int = 100_000,
        loss_function: str = "l2",
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__()
        device = torch.device(device)
        n_actions = action_spec.shape[-1] if action_spec.shape else int(action_spec.space.n)
        net = MLP(
            in_features=observation_dim,
            out_features=n_actions,
            num_cells=[hidden] * depth,
            activation_class=nn.ReLU,
            device=device,
        )
        self.qvalue = QValueActor(net, in_keys=["observation"], spec=action_spec.to(device))
        self.exploration = EGreedyModule(
            action_spec.to(device),
            eps_init=float(eps_init),
            eps_end=float(eps_end),
            annealing_num_steps=eps_steps,
            device=device,
        )
        self.eps_steps = eps_steps
        self._policy = TensorDictSequential(self.qvalue, self.exploration)
        self.loss = DQNLoss(
            self.qvalue, loss_function=loss_function, delay_value=True, action_space=action_spec
        )
        self.loss.make_value_estimator(gamma=gamma)
        self.target_updater = ForeachSoftUpdate(self.loss, tau=tau)
        # fused Adam (faster on CPU), stepped directly (bitwise torch's: torchrl_drs/optim.py)
        self.optimizer = DirectAdam(self.loss.parameters(), lr=lr)

    @property
    def policy(self) -> TensorDictSequential:
        """Epsilon-greedy under ``ExplorationType.RANDOM``; greedy under ``DETERMINISTIC``."""
        return self._policy

    def set_env_steps(self, steps: int) -> None:
        """Sets epsilon for ``steps`` env steps into the linear schedule."""
        e0, e1 = float(self.exploration.eps_init), float(self.exploration.eps_end)
        frac = min(1.0, steps / max(1, self.eps_steps))
        self.exploration.eps.fill_(e0 + (e1 - e0) * frac)

    def update(self, batch: TensorDictBase) -> TensorDict:
        """One TD update and a target soft update; returns ``loss`` and ``epsilon``."""
        out = self.loss(batch)
        if not torch.isfinite(out["loss"]):
            raise FloatingPointError("DQN update: non-finite loss")
        self.optimizer.zero_grad(set_to_none=True)
        out["loss"].backward()
        self.optimizer.step()
        self.target_updater.step()
        out = out.detach()
        out["epsilon"] = self.exploration.eps.detach().clone()
        return out

    def checkpoint_components(self) -> dict[str, Any]:
        """What a run checkpoint must hold to continue this agent."""
        return {"loss": self.loss, "optimizer": self.optimizer, "exploration": self.exploration}
