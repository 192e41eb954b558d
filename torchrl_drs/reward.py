"""The DrS stage reward: a pure function and the transform that writes it."""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data.tensor_specs import Composite, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_drs.modules import StageDiscriminator

__all__ = ["FORMULATIONS", "Formulation", "stage_reward", "StageRewardTransform"]

Formulation = Literal[
    "drs", "sum_tanh", "semi_sparse", "stage_offset", "sparse_stages", "gail_stages"
]
#: The reward formulations a config may name (``reward.formulation``): those of
#: :func:`stage_reward`, and ``"gail_stages"`` (:mod:`torchrl_drs.gail`, the appendix E.2
#: baseline, whose reward is :func:`torchrl_drs.gail.gail_stage_reward`).
FORMULATIONS: tuple[str, ...] = (
    "drs",
    "sum_tanh",
    "semi_sparse",
    "stage_offset",
    "sparse_stages",
    "gail_stages",
)


def _check_formulation(formulation: str) -> None:
    if formulation not in FORMULATIONS:
        raise ValueError(
            f"Unknown reward formulation {formulation!r}; expected one of {list(FORMULATIONS)}."
        )


def stage_reward(
    discriminator: StageDiscriminator,
    obs: torch.Tensor,
    stage: torch.Tensor,
    formulation: Formulation = "drs",
) -> torch.Tensor:
    """Computes the stage reward of next states ``obs`` at stage ``stage`` (no gradient).

    With ``K`` stages and ``h_k = tanh(D_k(s'))`` for a trained head ``k < K``
    (``0`` for an untrained head and for ``k = K``):

    - ``"drs"`` (docs/method.md §2): ``(3k + h_k) / (3K) - 2``, in ``(-2 - 1/(3K), -1]``;
      exactly ``-1`` at success, and the stage bands never overlap.
    - ``"sum_tanh"`` (the appendix E.3 ablation): ``sum_j h_j`` over all trained heads.
    - ``"semi_sparse"``: ``k``.
    - ``"stage_offset"``: the DrS formula without its discriminator term,
      ``k / K - 2`` (a control that isolates what the discriminator adds).
    - ``"sparse_stages"``: ``1`` at ``k = K`` (success), else ``0``: the env's sparse
      reward, read from the stage instead of the env, so that it can be recomputed at
      sample time (demo rows in the agent's batches, ``algo.demo_ratio``).

    Args:
        discriminator (StageDiscriminator): the heads (only read).
        obs (torch.Tensor): next observations ``[..., obs_dim]``.
        stage (torch.Tensor): their stages, ``[...]`` or ``[..., 1]``, in ``0..K``. On the
            CPU a value outside raises ``ValueError``; on an accelerator (where checking
            would be a host sync per call) it gets a NaN reward.
        formulation (str): one of :data:`FORMULATIONS`. Defaults to ``"drs"``.

    Returns:
        The reward, float32 of shape ``[..., 1]`` (TorchRL's reward layout).

    Examples:
        >>> import torch
        >>> disc = StageDiscriminator(obs_dim=2, n_stages=2)
        >>> stage_reward(disc, torch.zeros(3, 2), torch.tensor([0, 1, 2])).squeeze(-1)
        tensor([-2.0000, -1.5000, -1.0000])
    """
    _check_formulation(formulation)
    if formulation == "gail_stages":
        raise ValueError(
            "stage_reward: formulation 'gail_stages' needs its weight and a GAILDiscriminator; "
            "use torchrl_drs.gail.gail_stage_reward (or GAILStageRewardTransform)."
        )
    n = discriminator.n_stages
    k = stage.squeeze(-1) if stage.shape == (*obs.shape[:-1], 1) else stage
    if k.shape != obs.shape[:-1]:
        raise ValueError(
            f"stage_reward: stage has shape {tuple(stage.shape)}, expected {tuple(obs.shape[:-1])} "
            f"or {(*obs.shape[:-1], 1)} to match the observation {tuple(obs.shape)}."
        )
    k = k.long()
    invalid = None
    if k.numel() and _check_on_host(k):
        low, high = torch.aminmax(k)  # one pass
        low, high = int(low), int(high)
        if low < 0 or high > n:
            raise ValueError(
                f"stage_reward: stage values must be in 0..{n} (K={n}), got "
                f"[{low}, {high}]. Is the discriminator built for this task?"
            )
    elif k.numel():  # on an accelerator: no read-back per call; a bad stage gives NaN
        invalid = (k < 0) | (k > n)
        k = k.clamp(0, n)
    reward = _stage_reward(discriminator, obs, k, n, formulation)
    if invalid is not None:
        reward = reward.masked_fill(invalid.unsqueeze(-1), float("nan"))
    return reward


def _check_on_host(stage: torch.Tensor) -> bool:
    """Whether :func:`stage_reward` validates ``stage`` eagerly: on the CPU, where reading it is free.

    On an accelerator that read would be a device-to-host sync on every sample of the
    replay buffer; there an out-of-range stage yields a NaN reward instead, which the
    trainer's non-finite check stops on within the round.
    """
    return stage.device.type == "cpu"


def _stage_reward(
    discriminator: StageDiscriminator,
    obs: torch.Tensor,
    k: torch.Tensor,
    n: int,
    formulation: Formulation,
) -> torch.Tensor:
    if formulation == "semi_sparse":
        return k.to(torch.float32).unsqueeze(-1)
    if formulation == "stage_offset":
        return (k.to(torch.float32) / n - 2.0).unsqueeze(-1)
    if formulation == "sparse_stages":  # success closes every indicator, so k = K <=> success
        return (k == n).to(torch.float32).unsqueeze(-1)
    device = obs.device
    with torch.no_grad():
        param_device = discriminator.device
        h = torch.tanh(discriminator.logits(obs.to(param_device)))
        h = torch.where(discriminator.trained, h, torch.zeros_like(h)).to(device, torch.float32)
    if formulation == "sum_tanh":
        return h.sum(-1, keepdim=True)
    # drs: pick h_k, with a zero column for stage K (success has no head).
    h = torch.cat([h, h.new_zeros((*h.shape[:-1], 1))], -1)
    h_k = h.gather(-1, k.unsqueeze(-1))
    return (3.0 * k.unsqueeze(-1).to(torch.float32) + h_k) / (3.0 * n) - 2.0


class StageRewardTransform(Transform):
    """Writes the DrS stage reward computed by a :class:`StageDiscriminator`.

    Works in two places:

    - appended to an env (``env.append_transform(...)``): at every step it reads
      the next observation and stage and writes ``reward_key``, replacing the
      env's own reward;
    - appended to a replay buffer (``rb.append_transform(...)``): at sample time
      it reads ``("next", observation_key)`` and ``("next", stage_key)`` and
      rewrites ``("next", reward_key)`` with the discriminator's *current*
      weights, so stored transitions never carry a stale reward.

    The transform holds a reference to the discriminator (the same object the
    :class:`~torchrl_drs.DiscriminatorLoss` trains) and never lets a gradient
    flow through it.

    Args:
        discriminator (StageDiscriminator): the heads.
        formulation (str): see :func:`stage_reward`. Defaults to ``"drs"``.
        observation_key (NestedKey): defaults to ``"observation"``.
        stage_key (NestedKey): defaults to ``"stage"``.
        reward_key (NestedKey): defaults to ``"reward"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer
        >>> disc = StageDiscriminator(obs_dim=3, n_stages=1)
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(10), batch_size=4)
        >>> _ = rb.append_transform(StageRewardTransform(disc))
        >>> _ = rb.extend(TensorDict(next=TensorDict(
        ...     observation=torch.zeros(10, 3), stage=torch.ones(10, 1, dtype=torch.long),
        ...     reward=torch.zeros(10, 1)), batch_size=[10]))
        >>> rb.sample()["next", "reward"].squeeze(-1)  # stage K=1 is success
        tensor([-1., -1., -1., -1.])
    """

    def __init__(
        self,
        discriminator: StageDiscriminator,
        formulation: Formulation = "drs",
        observation_key: NestedKey = "observation",
        stage_key: NestedKey = "stage",
        reward_key: NestedKey = "reward",
    ) -> None:
        _check_formulation(formulation)
        if formulation == "gail_stages" and type(self)._reward is StageRewardTransform._reward:
            raise ValueError(
                "StageRewardTransform: formulation 'gail_stages' is written by "
                "torchrl_drs.gail.GAILStageRewardTransform(discriminator, weight)."
            )
        super().__init__(in_keys=[observation_key, stage_key], out_keys=[reward_key])
        self.discriminator = discriminator
        self.formulation = formulation
        self.observation_key = observation_key
        self.stage_key = stage_key
        self.reward_key = reward_key

    @property
    def replay_in_keys(self) -> list[NestedKey]:
        """What it reads of a stored transition at sample time: the next state's observation and stage."""
        return [unravel_key(("next", self.observation_key)), unravel_key(("next", self.stage_key))]

    @property
    def replay_out_keys(self) -> list[NestedKey]:
        """What it writes at sample time (a replay buffer need not store it): the next reward."""
        return [unravel_key(("next", self.reward_key))]

    def _write(self, td: TensorDictBase) -> TensorDictBase:
        obs = td.get(self.observation_key, None)
        stage = td.get(self.stage_key, None)
        if obs is None or stage is None:
            missing = self.observation_key if obs is None else self.stage_key
            raise KeyError(
                f"StageRewardTransform: key {missing!r} not found (keys: "
                f"{sorted(map(str, td.keys(True, True)))}). Put a StageIndicatorTransform "
                "before it, or set observation_key / stage_key."
            )
        td.set(self.reward_key, self._reward(obs, stage))
        return td

    def _reward(self, obs: torch.Tensor, stage: torch.Tensor) -> torch.Tensor:
        """The reward of next states ``obs`` at ``stage``, ``[..., 1]`` (a subclass may change it)."""
        return stage_reward(self.discriminator, obs, stage, self.formulation)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write(next_tensordict)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        # Replay-buffer path: a transition nests its next state under "next".
        if "next" in tensordict.keys():
            self._write(tensordict.get("next"))
            return tensordict
        return self._write(tensordict)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return tensordict_reset

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        shape = (*reward_spec.shape, 1)
        device = reward_spec.device
        reward_spec[self.reward_key] = Unbounded(shape=shape, dtype=torch.float32, device=device)
        return reward_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(formulation={self.formulation!r}, "
            f"n_stages={self.discriminator.n_stages}, reward_key={self.reward_key!r})"
        )
