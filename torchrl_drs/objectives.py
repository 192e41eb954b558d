"""The loss that trains the DrS discriminator heads."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from torchrl_drs.modules import StageDiscriminator

if TYPE_CHECKING:
    from torchrl_drs.buffers import StageBuffers

__all__ = ["DiscriminatorLoss", "discriminator_step"]


class DiscriminatorLoss(LossModule):
    """Per-head binary cross-entropy of the DrS discriminator (docs/method.md §3).

    Head ``k`` learns to tell "success for stage k" next states (label 1) from
    "failure for stage k" next states (label 0). All heads are computed in one
    batched pass, each on its own batch.

    Input layout (what :meth:`~torchrl_drs.StageBuffers.sample` returns): a
    TensorDict of batch size ``[K, N]`` with

    - ``("success", "observation")``: ``[K, N, obs_dim]``, row ``k`` = success states of head ``k``;
    - ``("failure", "observation")``: ``[K, N, obs_dim]``, failure states of head ``k``;
    - ``"has_data"`` (optional): bool ``[K, N]`` (or ``[K]``); ``False`` for a head with no
      success or no failure data yet, whose rows are padding.

    A head is *active* when it has data and is not ``done`` (head early stop).
    Inactive heads contribute nothing, get no gradient (``grad`` stays ``None``, so an
    optimiser leaves them untouched) and are reported. The loss changes no state: after
    ``optimizer.step()``, mark the stepped heads trained with
    ``disc.mark_trained(out["active_heads"])`` so the reward starts using them
    (:func:`~torchrl_drs.trainer.discriminator_step` does both).

    Output entries: ``loss_discriminator`` (sum of the active heads' losses),
    ``loss_per_head`` ``[K]`` (0 where inactive), ``accuracy_per_head`` ``[K]``
    (NaN where inactive), ``active_heads``, ``skipped_no_data``, ``skipped_done``
    (bool ``[K]``).

    Args:
        discriminator (StageDiscriminator): the heads to train.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> disc = StageDiscriminator(obs_dim=2, n_stages=2)
        >>> loss = DiscriminatorLoss(disc)
        >>> batch = TensorDict(
        ...     success=TensorDict(observation=torch.ones(2, 8, 2), batch_size=[2, 8]),
        ...     failure=TensorDict(observation=-torch.ones(2, 8, 2), batch_size=[2, 8]),
        ...     has_data=torch.tensor([True, False]).unsqueeze(-1).expand(2, 8),
        ...     batch_size=[2, 8],
        ... )
        >>> out = loss(batch)
        >>> out["loss_discriminator"].backward()
        >>> _ = disc.mark_trained(out["active_heads"])  # after optimizer.step()
        >>> out["skipped_no_data"], disc.trained
        (tensor([False,  True]), tensor([ True, False]))
    """

    @dataclass
    class _AcceptedKeys:
        """Maintains default values for all configurable tensordict keys.

        Attributes:
            success_observation (NestedKey): success states per head.
                Defaults to ``("success", "observation")``.
            failure_observation (NestedKey): failure states per head.
                Defaults to ``("failure", "observation")``.
            has_data (NestedKey): per-head data mask. Defaults to ``"has_data"``.
        """

        success_observation: NestedKey = ("success", "observation")
        failure_observation: NestedKey = ("failure", "observation")
        has_data: NestedKey = "has_data"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = ["loss_discriminator"]

    def __init__(self, discriminator: StageDiscriminator) -> None:
        super().__init__()
        self.discriminator = discriminator

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        disc = self.discriminator
        n = disc.n_stages
        success = tensordict.get(self.tensor_keys.success_observation)
        failure = tensordict.get(self.tensor_keys.failure_observation)
        for name, x in (("success", success), ("failure", failure)):
            if x.ndim != 3 or x.shape[0] != n:
                raise ValueError(
                    f"DiscriminatorLoss: {name} observations must be [K={n}, N, obs_dim], "
                    f"got {tuple(x.shape)}. Use StageBuffers.sample(n) to build the batch."
                )
        has_data = tensordict.get(self.tensor_keys.has_data, None)
        if has_data is None:
            has_data = torch.ones(n, dtype=torch.bool, device=success.device)
        elif has_data.ndim == 2:
            has_data = has_data.any(-1)
        # on the CPU: which heads get a gradient is decided in Python (per-head params)
        active = has_data.to("cpu", torch.bool) & ~disc.done.cpu()
        grad_heads = active if torch.is_grad_enabled() else None
        # the heads' weights stacked once for both sides
        weights = disc.stacked(grad_heads)
        logits_s = disc.logits_per_head(success, weights=weights)
        logits_f = disc.logits_per_head(failure, weights=weights)
        active = active.to(logits_s.device)
        # BCE with logits over the concatenated success (1) / failure (0) batch.
        per_head = 0.5 * (F.softplus(-logits_s).mean(-1) + F.softplus(logits_f).mean(-1))
        loss = (per_head * active).sum()
        with torch.no_grad():
            acc = 0.5 * ((logits_s > 0).float().mean(-1) + (logits_f < 0).float().mean(-1))
            acc = torch.where(active, acc, torch.full_like(acc, float("nan")))
        return TensorDict(
            {
                "loss_discriminator": loss,
                "loss_per_head": (per_head * active).detach(),
                "accuracy_per_head": acc,
                "active_heads": active,
                "skipped_no_data": ~has_data.to(active.device),
                "skipped_done": disc.done.clone(),
            },
            batch_size=[],
        )


def discriminator_step(
    loss: DiscriminatorLoss,
    optimizer: torch.optim.Optimizer,
    buffers: StageBuffers,
    batch_size: int,
) -> TensorDictBase | None:
    """One discriminator step for every head still training (docs/method.md §3); ``None`` if there is none.

    Raises :class:`FloatingPointError` before stepping when the loss is not finite.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_drs.buffers import StageBuffers
        >>> disc = StageDiscriminator(2, 1)
        >>> buffers = StageBuffers(1)
        >>> _ = buffers.add_demos(TensorDict(next=TensorDict(observation=torch.ones(4, 2)), batch_size=[4]))
        >>> discriminator_step(DiscriminatorLoss(disc), torch.optim.Adam(disc.parameters()), buffers, 8) is None
        True
    """
    disc = loss.discriminator
    has_data = buffers.has_data()  # once per step: the batch below reuses it
    # no head both open and with data (e.g. the trained ones done, the rest still empty)
    if not bool((has_data & ~disc.done.cpu()).any()):
        return None
    out = loss(buffers.sample(batch_size, has_data=has_data))
    if not torch.isfinite(out["loss_discriminator"]):
        raise FloatingPointError("non-finite loss_discriminator")
    optimizer.zero_grad(set_to_none=True)
    out["loss_discriminator"].backward()
    optimizer.step()
    loss.discriminator.mark_trained(out["active_heads"])  # only heads that took this step
    return out
