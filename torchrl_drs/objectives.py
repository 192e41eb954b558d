"""The loss that trains the DrS discriminator heads."""

from __future__ import annotations

import math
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

__all__ = ["DiscriminatorLoss", "NonFiniteSkip", "check_disc_every", "discriminator_step"]


class NonFiniteSkip:
    """Keeps an optimiser from stepping on a non-finite loss, reading the loss back only where that is free.

    Checking ``torch.isfinite(loss)`` in Python before each step is a device-to-host
    sync per update on a GPU. There, :meth:`arm` hands a fused Adam the flag as its
    ``found_inf`` (the input ``torch.amp.GradScaler`` uses), so the step of a
    non-finite loss is skipped on the device (parameters, moments and step count
    untouched), and accumulates which losses were non-finite; :meth:`check`, called
    once per round, reads that back once and raises :class:`FloatingPointError`
    naming them. On the CPU a read costs nothing and the device-side skip does not
    pay (the flag and its bookkeeping cost ~45 us a step, measured), so :meth:`arm`
    checks at once and raises before the step, as it does for an optimiser that is
    not fused (which cannot skip on the device).

    Args:
        names (tuple of str): one name per loss passed to :meth:`arm` (for the message).
        eager (bool, optional): ``True``: check in :meth:`arm` and raise there;
            ``False``: skip on the device (needs a fused optimiser; a non-fused one is
            still checked at once); ``None`` (default): eager for losses on the CPU.

    Examples:
        >>> import torch
        >>> p = torch.nn.Parameter(torch.ones(2))
        >>> opt = torch.optim.Adam([p], lr=0.1, fused=True)
        >>> guard = NonFiniteSkip(("loss",), eager=False)  # what the default does on a GPU
        >>> loss = (p * float("nan")).sum()
        >>> guard.arm(opt, loss)  # armed: the step may be skipped
        True
        >>> loss.backward(); opt.step()
        >>> p.detach()  # the step was skipped
        tensor([1., 1.])
        >>> guard.check()
        Traceback (most recent call last):
        ...
        FloatingPointError: non-finite ['loss'] (those steps were skipped: the parameters are the last finite step's)
        >>> NonFiniteSkip(("loss",)).arm(opt, loss)  # on the CPU: at once, before any step
        Traceback (most recent call last):
        ...
        FloatingPointError: non-finite ['loss'] (the step was not taken)
    """

    def __init__(self, names: tuple[str, ...], eager: bool | None = None) -> None:
        self.names = tuple(names)
        self.eager = eager
        self._bad: torch.Tensor | None = None  # bool [len(names)], on the losses' device

    def arm(self, optimizer: torch.optim.Optimizer, *losses: torch.Tensor) -> bool:
        """Sets ``optimizer`` to skip its next step if any of ``losses`` (one per name) is not finite.

        Returns ``True`` when it did so (the step may yet be skipped), ``False`` when it
        checked eagerly (see the class): then it raises :class:`FloatingPointError` at
        once on a non-finite loss, before any step.
        """
        if len(losses) != len(self.names):
            raise ValueError(f"NonFiniteSkip.arm: {len(losses)} losses for names {self.names}")
        eager = self.eager
        if eager is None:
            eager = _reads_are_free(losses[0])
        if not eager and not all(group.get("fused") for group in optimizer.param_groups):
            eager = True  # no device-side skip without a fused optimiser
        if eager:
            if getattr(optimizer, "found_inf", None) is not None:
                optimizer.found_inf = None  # armed for the device before: the step is plain now
            # math.isfinite of the scalar's value: the same answer as torch.isfinite for
            # a float loss, without its kernels (~0.2 us against ~4.5 us a loss here)
            finite = [math.isfinite(x.item()) for x in losses]
            if not all(finite):
                names = [n for n, ok in zip(self.names, finite, strict=True) if not ok]
                raise FloatingPointError(f"non-finite {names} (the step was not taken)")
            return False
        bad = ~torch.isfinite(torch.stack([x.detach().reshape(()).float() for x in losses]))
        optimizer.found_inf = bad.any().float()
        self._bad = bad if self._bad is None else self._bad | bad
        return True

    def check(self) -> None:
        """Raises :class:`FloatingPointError` if an armed step since the last check was skipped (one read)."""
        if self._bad is None:
            return
        bad, self._bad = self._bad.tolist(), None
        if any(bad):
            names = [n for n, b in zip(self.names, bad, strict=True) if b]
            raise FloatingPointError(
                f"non-finite {names} (those steps were skipped: the parameters are the "
                "last finite step's)"
            )


def _reads_are_free(t: torch.Tensor) -> bool:
    """Whether reading ``t`` back to Python costs no device sync (on the CPU): :class:`NonFiniteSkip`'s default."""
    return t.device.type == "cpu"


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
        # on the CPU: which heads get a gradient is decided in Python (per-head params);
        # StageBuffers.sample keeps has_data on the CPU and done_host() reads the device
        # only when done changed, so neither is a sync per step
        active = has_data.to("cpu", torch.bool) & ~disc.done_host()
        grad_heads = active if torch.is_grad_enabled() else None
        # the heads' weights stacked once for both sides
        weights = disc.stacked(grad_heads)
        logits_s = disc.logits_per_head(success, weights=weights)
        logits_f = disc.logits_per_head(failure, weights=weights)
        active = active.to(logits_s.device)
        # BCE with logits over the concatenated success (1) / failure (0) batch.
        per_head = 0.5 * (F.softplus(-logits_s).mean(-1) + F.softplus(logits_f).mean(-1))
        per_head = per_head * active
        with torch.no_grad():
            acc = 0.5 * ((logits_s > 0).float().mean(-1) + (logits_f < 0).float().mean(-1))
            acc = torch.where(active, acc, torch.full_like(acc, float("nan")))
        return TensorDict(
            {
                "loss_discriminator": per_head.sum(),
                "loss_per_head": per_head.detach(),
                "accuracy_per_head": acc,
                "active_heads": active,
                "skipped_no_data": ~has_data.to(active.device),
                "skipped_done": disc.done.clone(),
            },
            batch_size=[],
        )


def check_disc_every(owner: str, every: object) -> None:
    """Refuses a discriminator schedule (``reward.disc.every``) that is not a positive integer.

    The check of both learning phases (DrS's and GAIL's), which take a step after every
    ``every``-th agent update.

    Examples:
        >>> check_disc_every("RewardLearning", 4)
        >>> check_disc_every("RewardLearning", 0)
        Traceback (most recent call last):
        ...
        ValueError: RewardLearning: every (agent updates per discriminator step, reward.disc.every) must be a positive integer, got 0.
    """
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(
            f"{owner}: every (agent updates per discriminator step, reward.disc.every) "
            f"must be a positive integer, got {every!r}."
        )


def discriminator_step(
    loss: DiscriminatorLoss,
    optimizer: torch.optim.Optimizer,
    buffers: StageBuffers,
    batch_size: int,
    guard: NonFiniteSkip | None = None,
) -> TensorDictBase | None:
    """One discriminator step for every head still training (docs/method.md §3); ``None`` if there is none.

    Raises :class:`FloatingPointError` before stepping when the loss is not finite;
    with a ``guard`` (:class:`NonFiniteSkip`) on an accelerator, the step is skipped on
    the device instead and ``guard.check()`` raises later, without a host read per step.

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
    # no head both open and with data (e.g. the trained ones done, the rest still empty);
    # host-side lists, not a read of a device tensor
    open_heads = zip(has_data.tolist(), disc.done_host().tolist(), strict=True)
    if not any(has and not done for has, done in open_heads):
        return None
    out = loss(buffers.sample(batch_size, has_data=has_data))
    skippable = False  # whether the step below may be skipped on the device
    if guard is None:
        if not math.isfinite(out["loss_discriminator"].item()):
            raise FloatingPointError("non-finite loss_discriminator")
    else:
        skippable = guard.arm(optimizer, out["loss_discriminator"])
    optimizer.zero_grad(set_to_none=True)
    out["loss_discriminator"].backward()
    optimizer.step()
    stepped = out["active_heads"]  # only heads that took this step (none if it was skipped)
    if skippable:
        stepped = stepped & torch.isfinite(out["loss_discriminator"].detach())
    disc.mark_trained(stepped)
    return out
