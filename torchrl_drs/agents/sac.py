"""SAC with the paper's architecture, built from torchrl parts (docs/method.md §6)."""

from __future__ import annotations

import contextlib
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import InteractionType, TensorDictModule
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator
from torchrl.modules.distributions import TanhNormal
from torchrl.objectives import group_optimizers

from torchrl_drs.agents.sac_loss import DirectSACLoss
from torchrl_drs.agents.target_update import ForeachSoftUpdate
from torchrl_drs.objectives import NonFiniteSkip
from torchrl_drs.optim import DirectAdam

__all__ = ["SACAgent", "TanhLogStd"]


class TanhLogStd(nn.Module):
    """Splits an MLP output into ``loc`` and ``scale`` with the log-std squashed into ``[min, max]``.

    CleanRL / reference DrS style: ``log_std = min + (max - min) * (tanh(x) + 1) / 2``.

    Examples:
        >>> import torch
        >>> loc, scale = TanhLogStd(-5.0, 2.0)(torch.zeros(3, 4))
        >>> loc.shape, round(float(scale[0, 0].log()), 3)
        (torch.Size([3, 2]), -1.5)
    """

    def __init__(self, log_std_min: float = -5.0, log_std_max: float = 2.0) -> None:
        super().__init__()
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(loc, scale)`` from ``x [..., 2 * A]``: its first half, and the exp of the squashed second half."""
        loc, log_std = x.chunk(2, -1)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (
            torch.tanh(log_std) + 1
        )
        return loc, log_std.exp()


class SACAgent(nn.Module):
    """A SAC agent: tanh-Gaussian actor, twin critics with targets, auto-tuned entropy.

    Built from torchrl's :class:`~torchrl.objectives.SACLoss` (as
    :class:`~torchrl_drs.agents.sac_loss.DirectSACLoss`: the same losses, computed
    without torchrl's functional-call overhead), :class:`~torchrl.objectives.SoftUpdate` (as
    :class:`~torchrl_drs.agents.target_update.ForeachSoftUpdate`, one foreach lerp) and Adam optimizers. Critics
    bootstrap through time-limit truncation and not through termination (torchrl's
    value estimators read ``("next", "terminated")``).

    Args:
        observation_dim (int): observation size.
        action_spec (TensorSpec): the env's (unbatched) bounded action spec.
        hidden (int): width of each hidden layer. Defaults to ``256``.
        depth (int): number of hidden layers. Defaults to ``3``.
        gamma (float): discount. Defaults to ``0.8``.
        tau (float): target smoothing. Defaults to ``0.005``.
        lr (float): Adam learning rate of actor, critics and entropy. Defaults to ``3e-4``.
        log_std_min, log_std_max (float): the actor's log-std range. Defaults to ``-5, 2``.
        alpha_init (float): initial entropy coefficient. Defaults to ``1.0``.
        target_entropy (float or "auto"): ``"auto"`` is ``-|A|``.
        autocast (str, optional): ``"bf16"`` runs the losses' forward passes under
            ``torch.autocast(dtype=torch.bfloat16)`` (weights, optimizer states and the
            backward accumulation stay float32). ``None`` (default): float32 throughout.
        device: where the networks live.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> agent = SACAgent(5, Bounded(-1.0, 1.0, shape=(2,)), hidden=16, depth=1)
        >>> batch = TensorDict(observation=torch.randn(8, 5), action=torch.rand(8, 2) * 2 - 1,
        ...     next=TensorDict(observation=torch.randn(8, 5), reward=torch.randn(8, 1),
        ...         done=torch.zeros(8, 1, dtype=torch.bool), terminated=torch.zeros(8, 1, dtype=torch.bool),
        ...         batch_size=[8]), batch_size=[8])
        >>> sorted(agent.update(batch).keys())[:3]
        ['alpha', 'entropy', 'loss_actor']
        >>> agent.policy(TensorDict(observation=torch.zeros(5))).get("action").shape
        torch.Size([2])
    """

    def __init__(
        self,
        observation_dim: int,
        action_spec: TensorSpec,
        *,
        hidden: int = 256,
        depth: int = 3,
        gamma: float = 0.8,
        tau: float = 0.005,
        lr: float = 3e-4,
        log_std_min: float = -5.0,
        log_std_max: float = 2.0,
        alpha_init: float = 1.0,
        target_entropy: float | str = "auto",
        autocast: str | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__()
        device = torch.device(device)
        if autocast not in (None, "bf16"):
            raise ValueError(f"algo.agent.autocast: expected null or 'bf16', got {autocast!r}.")
        self._autocast = autocast is not None
        self._device_type = device.type
        action_dim = action_spec.shape[-1]
        cells = [hidden] * depth
        actor_net = nn.Sequential(
            MLP(
                in_features=observation_dim,
                out_features=2 * action_dim,
                num_cells=cells,
                activation_class=nn.ReLU,
                device=device,
            ),
            TanhLogStd(log_std_min, log_std_max),
        )
        self.actor = ProbabilisticActor(
            TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
            in_keys=["loc", "scale"],
            spec=action_spec.to(device),
            distribution_class=TanhNormal,
            distribution_kwargs={
                "low": action_spec.space.low.to(device),
                "high": action_spec.space.high.to(device),
                "tanh_loc": False,
            },
            default_interaction_type=InteractionType.RANDOM,
            return_log_prob=False,
        )
        qnet = MLP(
            in_features=observation_dim + action_dim,
            out_features=1,
            num_cells=cells,
            activation_class=nn.ReLU,
            device=device,
        )
        self.qvalue = ValueOperator(qnet, in_keys=["observation", "action"])
        # torchrl's SACLoss with its forward computed directly (bitwise the same losses,
        # 1.5x less time per update at the CPU configs' sizes, no host reads): sac_loss.py
        self.loss = DirectSACLoss(
            actor_network=self.actor,
            qvalue_network=self.qvalue,
            num_qvalue_nets=2,
            loss_function="l2",
            delay_actor=False,
            delay_qvalue=True,
            alpha_init=alpha_init,
            target_entropy=target_entropy,
            # a loop over the two critics beats torch.vmap on CPU (1.05-1.37x measured,
            # benchmarks/bench_sac_update.py); identical losses and state_dict layout
            deactivate_vmap=True,
        )
        self.loss.make_value_estimator(gamma=gamma)
        self.target_updater = ForeachSoftUpdate(self.loss, tau=tau)
        critic_params = list(self.loss.qvalue_network_params.flatten_keys().values())
        actor_params = list(self.loss.actor_network_params.flatten_keys().values())
        # fused Adam: 1.09-1.23x per update on CPU (torch's default there is a per-parameter
        # loop); DirectAdam: the same fused step without torch.optim's per-step Python
        # (bitwise the same update, torchrl_drs/optim.py)
        self._guard = NonFiniteSkip(("loss_actor", "loss_qvalue", "loss_alpha"))
        self.optimizer = group_optimizers(
            DirectAdam(actor_params, lr=lr),
            DirectAdam(critic_params, lr=lr),
            DirectAdam([self.loss.log_alpha], lr=lr),
        )

    @property
    def policy(self) -> ProbabilisticActor:
        """The actor (stochastic under ``ExplorationType.RANDOM``, its mode under ``DETERMINISTIC``)."""
        return self.actor

    def update(self, batch: TensorDictBase) -> TensorDict:
        """One SAC update (critics, actor, entropy) and a target soft update; returns the loss entries.

        An update whose losses are not all finite is not taken: on an accelerator it is
        skipped on the device, with no host read, and :meth:`check_finite` reports it; on
        the CPU (where the read is free) this raises :class:`FloatingPointError` at once.
        """
        # torch.autocast(enabled=False) still costs ~5 us to enter and leave: only when on
        autocast = (
            torch.autocast(self._device_type, dtype=torch.bfloat16)
            if self._autocast
            else contextlib.nullcontext()
        )
        with autocast:
            out = self.loss(batch)
        losses = [out[k] for k in self._guard.names]
        total = losses[0] + losses[1] + losses[2]
        # a non-finite loss: raises here on the CPU, or skips the step on the device (fused
        # Adam) and check_finite() raises (objectives.NonFiniteSkip)
        try:
            self._guard.arm(self.optimizer, *losses)
        except FloatingPointError as err:
            raise FloatingPointError(f"SAC update: {err}") from None
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        self.optimizer.step()
        self.target_updater.step()
        return out.detach()

    def check_finite(self) -> None:
        """Raises :class:`FloatingPointError` if an update since the last call had a non-finite loss.

        Such an update was skipped (networks, Adam state and targets' sources are those
        of the last finite update). One device-to-host read, for the trainer to call
        once per round instead of once per update.
        """
        try:
            self._guard.check()
        except FloatingPointError as err:
            raise FloatingPointError(f"SAC update: {err}") from None

    def set_env_steps(self, steps: int) -> None:
        """SAC has no step-based schedule (kept for the trainer's agent interface)."""

    def checkpoint_components(self) -> dict[str, Any]:
        """What a run checkpoint must hold: networks (online and target), entropy coefficient, optimizers."""
        return {"loss": self.loss, "optimizer": self.optimizer}
