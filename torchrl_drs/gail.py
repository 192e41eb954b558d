"""GAIL with stage indicators: the agent-vs-demo ablation baseline of DrS (paper appendix E.2).

DrS trains, per stage, a *success-vs-failure* discriminator. This baseline swaps that
for the discriminator of GAIL (Ho & Ermon, 2016), which tells the demonstrations'
states (label 1) from the agent's own states (label 0), and keeps the stage
information only through the semi-sparse reward it is added to:

    r(s') = k(s') + w * g(s'),    g(s') = -log(1 - D(s')),   D = sigmoid(logit)

with ``k`` the stage index of ``s'`` (the semi-sparse reward) and ``w`` the config key
``reward.weight``. The same formula rewards the agent in both phases: while the
discriminator trains (``drs-learn reward=gail_stages demos=...``) and, frozen, on the
test tasks (``drs-reuse reward=gail_stages reward.checkpoint=<run>/reward.pt``).

The parts, each in the role its DrS counterpart has:

- :class:`GAILDiscriminator` (cf. :class:`~torchrl_drs.StageDiscriminator`): one head
  of the DrS architecture over the next observation; it is saved as a reward artifact
  (:func:`~torchrl_drs.artifact.save_reward`) and checked and frozen at reuse like one.
- :class:`GAILStageRewardTransform` (cf. :class:`~torchrl_drs.StageRewardTransform`):
  writes ``r`` at replay-buffer sample time, with the discriminator's current weights.
- :class:`AgentDemoBuffers` (cf. :class:`~torchrl_drs.StageBuffers`): the positives
  (demo next states) and negatives (every next state the agent visited).
- :class:`GAILLearning` (cf. :class:`~torchrl_drs.builders.RewardLearning`): what the
  learning phase adds to the loop; its discriminator step is torchrl's
  :class:`~torchrl.objectives.GAILLoss`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F
from omegaconf import DictConfig
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.objectives import GAILLoss

from torchrl_drs.objectives import NonFiniteSkip, check_disc_every
from torchrl_drs.optim import DirectAdam
from torchrl_drs.reward import StageRewardTransform

__all__ = [
    "FORMULATION",
    "AgentDemoBuffers",
    "GAILDiscriminator",
    "GAILLearning",
    "GAILStageRewardTransform",
    "gail_reward",
    "gail_stage_reward",
    "make_gail_learning",
]

#: The ``reward.formulation`` of this baseline (``conf/reward/gail_stages.yaml``).
FORMULATION = "gail_stages"


class GAILDiscriminator(nn.Module):
    """The agent-vs-demo discriminator: ``Linear(obs_dim, hidden) -> Sigmoid -> Linear(hidden, 1)``.

    One head of the DrS architecture (docs/method.md §3), so the two discriminators
    differ only in what they are trained to tell apart. Its logit is high on states
    that look like the demonstrations' and low on the agent's. It reads the same
    next observation as DrS (stage indicators appended).

    ``n_stages`` is the task's ``K``: the discriminator has one head whatever ``K``,
    but the reward it is part of adds the stage index ``0..K`` (the semi-sparse term),
    and the artifact records ``K`` so that reuse checks the env's stage layout exactly
    as for a DrS reward. The ``trained`` / ``done`` masks (shape ``[1]``) play their
    DrS roles: ``g`` is 0 until the discriminator took a step, and reuse marks it done.

    Args:
        obs_dim (int): observation size (including the appended stage indicators).
        n_stages (int): the task's number of stages ``K``.
        hidden (int): hidden width. Defaults to ``32`` (a DrS head's).

    Examples:
        >>> import torch
        >>> disc = GAILDiscriminator(obs_dim=5, n_stages=3)
        >>> disc.logits(torch.randn(7, 5)).shape
        torch.Size([7, 1])
        >>> disc.trained, disc.n_stages
        (tensor([False]), 3)
    """

    def __init__(self, obs_dim: int, n_stages: int, hidden: int = 32) -> None:
        super().__init__()
        if obs_dim < 1 or n_stages < 1 or hidden < 1:
            raise ValueError(
                "GAILDiscriminator: obs_dim, n_stages and hidden must be >= 1, got "
                f"obs_dim={obs_dim}, n_stages={n_stages}, hidden={hidden}."
            )
        self.obs_dim, self.n_stages, self.hidden = obs_dim, n_stages, hidden
        self.net = nn.Sequential(nn.Linear(obs_dim, hidden), nn.Sigmoid(), nn.Linear(hidden, 1))
        self.register_buffer("trained", torch.zeros(1, dtype=torch.bool))
        self.register_buffer("done", torch.zeros(1, dtype=torch.bool))

    @property
    def device(self) -> torch.device:
        """The device of the weights."""
        return self.net[0].weight.device

    def logits(self, obs: torch.Tensor) -> torch.Tensor:
        """``logit D(s')`` of observations ``[..., obs_dim]``, shape ``[..., 1]``.

        Examples:
            >>> import torch
            >>> GAILDiscriminator(3, 2).logits(torch.zeros(3)).shape
            torch.Size([1])
        """
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(
                f"GAILDiscriminator: observation has {obs.shape[-1]} features, the "
                f"discriminator was built for obs_dim={self.obs_dim}. Check the "
                "observation key and that the stage indicators are appended."
            )
        return self.net(obs.to(self.net[0].weight.dtype))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Same as :meth:`logits`."""
        return self.logits(obs)

    def probability_module(self, observation_key: NestedKey = "observation") -> TensorDictModule:
        """``D(s')`` (a probability, what :class:`~torchrl.objectives.GAILLoss` reads) as a TensorDictModule.

        It shares this module's parameters; its output key is GAILLoss's default
        ``"d_logits"`` (which, despite the name, GAILLoss feeds to ``BCELoss``: a
        probability in ``[0, 1]``).

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> module = GAILDiscriminator(3, 1).probability_module()
            >>> module(TensorDict(observation=torch.zeros(2, 3), batch_size=[2]))["d_logits"].shape
            torch.Size([2, 1])
        """
        return TensorDictModule(
            nn.Sequential(self.net, nn.Sigmoid()), in_keys=[observation_key], out_keys=["d_logits"]
        )

    def mark_trained(self, heads: torch.Tensor | bool = True) -> GAILDiscriminator:
        """Marks the discriminator trained (after an optimiser step): the reward starts using it.

        Examples:
            >>> GAILDiscriminator(3, 2).mark_trained().trained
            tensor([True])
        """
        self.trained |= torch.as_tensor(heads, dtype=torch.bool, device=self.trained.device)
        return self

    def freeze(self) -> GAILDiscriminator:
        """Marks it done and stops gradients (reward reuse); ``trained`` is kept.

        Examples:
            >>> disc = GAILDiscriminator(3, 2).freeze()
            >>> disc.done, any(p.requires_grad for p in disc.parameters())
            (tensor([True]), False)
        """
        self.done.fill_(True)
        self.requires_grad_(False)
        return self

    def extra_repr(self) -> str:
        return f"obs_dim={self.obs_dim}, n_stages={self.n_stages}, hidden={self.hidden}"


def gail_reward(discriminator: GAILDiscriminator, obs: torch.Tensor) -> torch.Tensor:
    """GAIL's reward ``g(s') = -log(1 - D(s')) = softplus(logit)`` (no gradient); 0 while untrained.

    The reward of the original GAIL (Ho & Ermon, 2016: the policy's cost is
    ``log D_agent = log(1 - D)``), which the paper's ablation trains: it is ``>= 0``,
    large on demo-like states and near 0 on states the discriminator knows as the
    agent's. Computed as ``softplus`` of the logit, so it stays finite where ``D``
    rounds to 1.

    Returns:
        float32 ``[..., 1]``.

    Examples:
        >>> import torch
        >>> disc = GAILDiscriminator(2, 1)
        >>> gail_reward(disc, torch.zeros(3, 2)).squeeze(-1)  # untrained: 0
        tensor([0., 0., 0.])
        >>> _ = disc.mark_trained()
        >>> bool((gail_reward(disc, torch.zeros(3, 2)) > 0).all())
        True
    """
    with torch.no_grad():
        g = F.softplus(discriminator.logits(obs.to(discriminator.device)))
        g = torch.where(discriminator.trained, g, torch.zeros_like(g))
    return g.to(obs.device, torch.float32)


def gail_stage_reward(
    discriminator: GAILDiscriminator, obs: torch.Tensor, stage: torch.Tensor, weight: float
) -> torch.Tensor:
    """The baseline's reward ``k + weight * g(s')`` (semi-sparse plus weighted GAIL), ``[..., 1]``.

    Args:
        discriminator (GAILDiscriminator): only read.
        obs (torch.Tensor): next observations ``[..., obs_dim]``.
        stage (torch.Tensor): their stages ``[...]`` or ``[..., 1]``, in ``0..K``.
        weight (float): ``w`` (``reward.weight``), ``>= 0``.

    Examples:
        >>> import torch
        >>> disc = GAILDiscriminator(2, 2)  # untrained: the semi-sparse reward alone
        >>> gail_stage_reward(disc, torch.zeros(3, 2), torch.tensor([0, 1, 2]), 0.1).squeeze(-1)
        tensor([0., 1., 2.])
    """
    from torchrl_drs.reward import stage_reward

    # the semi-sparse term and its stage checks are stage_reward's (it reads only K)
    k = stage_reward(discriminator, obs, stage, "semi_sparse")
    return k + weight * gail_reward(discriminator, obs)


class GAILStageRewardTransform(StageRewardTransform):
    """Writes :func:`gail_stage_reward` (``k + w * g(s')``): on an env, or on a replay buffer at sample time.

    Same keys and places as :class:`~torchrl_drs.StageRewardTransform` (whose
    plumbing it keeps); on a replay buffer it recomputes the reward with the
    discriminator's current weights, so stored transitions never carry a stale one.

    Args:
        discriminator (GAILDiscriminator): the discriminator (only read).
        weight (float): ``w``, ``>= 0``.
        observation_key, stage_key, reward_key (NestedKey): as for StageRewardTransform.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(10), batch_size=4)
        >>> _ = rb.append_transform(GAILStageRewardTransform(GAILDiscriminator(3, 2), weight=0.1))
        >>> _ = rb.extend(TensorDict(next=TensorDict(
        ...     observation=torch.zeros(10, 3), stage=torch.ones(10, 1, dtype=torch.long),
        ...     reward=torch.zeros(10, 1)), batch_size=[10]))
        >>> rb.sample()["next", "reward"].squeeze(-1)  # untrained discriminator: k
        tensor([1., 1., 1., 1.])
    """

    def __init__(
        self,
        discriminator: GAILDiscriminator,
        weight: float,
        observation_key: NestedKey = "observation",
        stage_key: NestedKey = "stage",
        reward_key: NestedKey = "reward",
    ) -> None:
        if not weight >= 0:
            raise ValueError(f"GAILStageRewardTransform: weight must be >= 0, got {weight!r}.")
        super().__init__(discriminator, FORMULATION, observation_key, stage_key, reward_key)
        self.weight = float(weight)

    def _reward(self, obs: torch.Tensor, stage: torch.Tensor) -> torch.Tensor:
        return gail_stage_reward(self.discriminator, obs, stage, self.weight)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(weight={self.weight}, n_stages={self.discriminator.n_stages})"
        )


class AgentDemoBuffers:
    """GAIL's two pools of next observations: the demos' (positives) and the agent's (negatives).

    Unlike :class:`~torchrl_drs.StageBuffers`, nothing is routed by episode: every next
    state the agent visits is a negative, its successes included (GAIL's discriminator
    knows no stages or success), stored as it arrives. Sampling draws ``n`` of each,
    uniformly with replacement, over the whole run (the off-policy GAIL of
    Kostrikov et al., 2019, which samples agent states from the replay buffer), in the
    layout :class:`~torchrl.objectives.GAILLoss` reads. The state-only discriminator
    reads no action, but GAILLoss always fetches one: the batch carries a zero-width
    ``"action"`` / ``"collector_action"`` (``[n, 0]``).

    Args:
        capacity (int): agent rows kept (the oldest are overwritten beyond it).
        demo_capacity (int): demo rows kept. Defaults to ``200_000``.
        device (str or torch.device): where the rows live. Defaults to ``"cpu"``.
        observation_key (NestedKey): the observation under ``"next"``. Defaults to ``"observation"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> buffers = AgentDemoBuffers(capacity=100)
        >>> buffers.add_demos(TensorDict(next=TensorDict(observation=torch.ones(5, 3)), batch_size=[5]))
        5
        >>> _ = buffers.extend(TensorDict(next=TensorDict(observation=torch.zeros(2, 4, 3)),
        ...     batch_size=[2, 4]))  # a collector batch [num_envs, T]
        >>> buffers.sizes, bool(buffers.has_data())
        ([5, 8], True)
        >>> batch = buffers.sample(6)
        >>> batch["observation"].shape, batch["collector_observation"].shape, batch["action"].shape
        (torch.Size([6, 3]), torch.Size([6, 3]), torch.Size([6, 0]))
    """

    def __init__(
        self,
        capacity: int,
        demo_capacity: int = 200_000,
        device: str | torch.device = "cpu",
        observation_key: NestedKey = "observation",
    ) -> None:
        if capacity < 1 or demo_capacity < 1:
            raise ValueError(
                f"AgentDemoBuffers: capacities must be >= 1, got capacity={capacity}, "
                f"demo_capacity={demo_capacity}."
            )
        self.capacity, self.demo_capacity = int(capacity), int(demo_capacity)
        self.device = torch.device(device)
        self.observation_key = observation_key
        self._demo = self._make(self.demo_capacity)
        self._agent = self._make(self.capacity)
        self._obs_dim: int | None = None

    def _make(self, capacity: int) -> ReplayBuffer:
        return ReplayBuffer(
            storage=LazyTensorStorage(capacity, device=self.device), sampler=RandomSampler()
        )

    def held_bytes(self) -> int:
        """Bytes of the rows both pools hold (what :meth:`state_dict` saves of them).

        Examples:
            >>> AgentDemoBuffers(capacity=10).held_bytes()
            0
        """
        from torchrl_drs.replay import filled_bytes

        return filled_bytes(self._demo.storage) + filled_bytes(self._agent.storage)

    @property
    def sizes(self) -> list[int]:
        """Rows held: ``[demo, agent]``."""
        return [len(self._demo), len(self._agent)]

    def has_data(self) -> bool:
        """Whether both pools hold rows (a discriminator step needs both)."""
        return len(self._demo) > 0 and len(self._agent) > 0

    def _rows(self, td: TensorDictBase, what: str) -> torch.Tensor:
        obs = td.get(("next", self.observation_key), None)
        if obs is None:
            raise KeyError(
                f"AgentDemoBuffers.{what}: needs ('next', {self.observation_key!r}); got keys "
                f"{sorted(map(str, td.keys(True, True)))}."
            )
        if self._obs_dim is None:
            self._obs_dim = int(obs.shape[-1])
        elif obs.shape[-1] != self._obs_dim:
            raise ValueError(
                f"AgentDemoBuffers.{what}: observations have {obs.shape[-1]} features, the "
                f"rows already held have {self._obs_dim}. One AgentDemoBuffers holds one layout."
            )
        return obs.reshape(-1, obs.shape[-1]).to(self.device)

    def add_demos(self, td: TensorDictBase) -> int:
        """Adds the demos' ``("next", observation_key)`` rows (the positives); returns how many."""
        obs = self._rows(td, "add_demos")
        self._demo.extend(TensorDict(observation=obs, batch_size=obs.shape[:1]))
        return int(obs.shape[0])

    def extend(self, td: TensorDictBase) -> None:
        """Adds every next state of a collector batch (any batch shape) as negatives."""
        obs = self._rows(td, "extend")
        self._agent.extend(TensorDict(observation=obs, batch_size=obs.shape[:1]))

    def drop_pending(self) -> int:
        """Nothing waits for an episode's end here (the trainer calls this on resume); returns 0."""
        return 0

    def sample(self, n: int) -> TensorDict:
        """``n`` demo and ``n`` agent rows in GAILLoss's layout (expert: ``"observation"``, agent: ``"collector_observation"``)."""
        if not self.has_data():
            raise RuntimeError(
                f"AgentDemoBuffers.sample: needs demo and agent rows, holds {self.sizes} "
                "([demo, agent]). Pass demos= to the learning run."
            )
        demo = self._demo.sample(n)["observation"]
        agent = self._agent.sample(n)["observation"]
        none = demo.new_zeros(n, 0)
        return TensorDict(
            observation=demo,
            action=none,
            collector_observation=agent,
            collector_action=none,
            batch_size=[n],
        )

    def state_dict(self) -> dict[str, Any]:
        """Rows and write cursors, plain tensors and ints (a run checkpoint component).

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> a = AgentDemoBuffers(capacity=10)
            >>> _ = a.add_demos(TensorDict(next=TensorDict(observation=torch.ones(3, 2)), batch_size=[3]))
            >>> b = AgentDemoBuffers(capacity=10)
            >>> b.load_state_dict(a.state_dict())
            >>> b.sizes
            [3, 0]
        """
        out: dict[str, Any] = {
            "capacity": self.capacity,
            "demo_capacity": self.demo_capacity,
            "obs_dim": self._obs_dim,
        }
        for name, buf in (("demo", self._demo), ("agent", self._agent)):
            n = len(buf)
            out[f"{name}_rows"] = buf.storage[:n]["observation"].clone() if n else torch.zeros(0)
            out[f"{name}_cursor"] = int(getattr(buf._writer, "_cursor", n))
        return out

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restores what :meth:`state_dict` saved."""
        self.capacity, self.demo_capacity = int(state["capacity"]), int(state["demo_capacity"])
        self._demo, self._agent = self._make(self.demo_capacity), self._make(self.capacity)
        self._obs_dim = state["obs_dim"]
        for name, buf, cap in (
            ("demo", self._demo, self.demo_capacity),
            ("agent", self._agent, self.capacity),
        ):
            rows = state[f"{name}_rows"]
            if rows.shape[0]:
                buf.extend(TensorDict(observation=rows.to(self.device), batch_size=rows.shape[:1]))
                buf._writer._cursor = int(state[f"{name}_cursor"]) % cap  # torchrl's own cursor

    def __repr__(self) -> str:
        return f"{type(self).__name__}(demo={self.sizes[0]}, agent={self.sizes[1]})"


@dataclass
class GAILLearning:
    """What the learning phase adds to the loop for ``reward=gail_stages``; the same hooks as :class:`~torchrl_drs.builders.RewardLearning`.

    The trainer calls :meth:`route` with every collector batch, :meth:`step` after
    every ``every``-th agent update (one discriminator step; ``every=1``, the default,
    steps after each update, as DrS does),
    :meth:`end_window` per logging window, and checkpoints
    :meth:`checkpoint_components`. The discriminator step is torchrl's
    :class:`~torchrl.objectives.GAILLoss` (binary cross-entropy, demos 1, agent 0;
    no gradient penalty, as in the original GAIL) over ``batch_size`` demo and
    ``batch_size`` agent states. It trains for the whole run: GAIL has no
    counterpart of DrS's head early stop.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> disc = GAILDiscriminator(3, 2)
        >>> learning = GAILLearning.build(disc, AgentDemoBuffers(64), lr=1e-2, batch_size=16)
        >>> _ = learning.buffers.add_demos(TensorDict(next=TensorDict(
        ...     observation=torch.ones(32, 3)), batch_size=[32]))
        >>> learning.route(TensorDict(next=TensorDict(observation=-torch.ones(2, 16, 3)),
        ...     batch_size=[2, 16]))
        >>> recorded = {}
        >>> for _ in range(50):
        ...     _ = learning.step(recorded.__setitem__)
        >>> sorted(recorded), float(recorded["gail/accuracy"])
        (['gail/accuracy', 'gail/d_agent', 'gail/d_demo', 'gail/loss'], 1.0)
        >>> learning.end_window()
        {'gail/demo_rows': 32.0, 'gail/agent_rows': 32.0, 'gail/trained': 1.0}
    """

    discriminator: GAILDiscriminator
    buffers: AgentDemoBuffers
    loss: GAILLoss
    optimizer: torch.optim.Optimizer
    batch_size: int
    every: int = 1  # agent updates per discriminator step (reward.disc.every)
    _guard: NonFiniteSkip = field(default_factory=lambda: NonFiniteSkip(("gail/loss",)))

    def __post_init__(self) -> None:
        check_disc_every("GAILLearning", self.every)

    @classmethod
    def build(
        cls,
        discriminator: GAILDiscriminator,
        buffers: AgentDemoBuffers,
        lr: float = 3e-4,
        batch_size: int = 1024,
        every: int = 1,
    ) -> GAILLearning:
        """GAILLoss over ``discriminator`` (sharing its parameters) and Adam at ``lr``; a step every ``every`` agent updates."""
        loss = GAILLoss(discriminator.probability_module(), reduction="mean")
        # GAILLoss holds the module's own Parameter objects: stepping them moves the reward
        optimizer = DirectAdam(discriminator.parameters(), lr=lr)  # fused, bitwise torch's
        return cls(discriminator, buffers, loss, optimizer, int(batch_size), every)

    def route(self, batch: TensorDictBase) -> None:
        """Stores the batch's next states as negatives."""
        self.buffers.extend(batch)

    def step(self, record: Callable[[str, Any], None] | None = None) -> TensorDictBase | None:
        """One GAILLoss step; ``None`` until there are demo and agent states.

        ``record`` gets ``gail/loss``, ``gail/accuracy`` (demos with ``D > 0.5`` and agent
        states with ``D < 0.5``, half each) and the mean ``D`` on each side, measured on
        the step's batch before the step. A non-finite loss raises at once on the CPU,
        or skips its step on the device (no host read per step) and :meth:`check_finite`
        raises.
        """
        if not self.buffers.has_data():
            return None
        batch = self.buffers.sample(self.batch_size)
        out = self.loss(batch)
        loss = out["loss"]
        self._guard.arm(self.optimizer, loss)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.discriminator.mark_trained()
        if record is not None:
            with torch.no_grad():  # one more tiny batched forward, for the window's means
                d = torch.sigmoid(
                    self.discriminator.logits(
                        torch.cat([batch["observation"], batch["collector_observation"]])
                    )
                ).squeeze(-1)
                d_demo, d_agent = d[: self.batch_size], d[self.batch_size :]
            record("gail/loss", loss.detach())
            record(
                "gail/accuracy",
                0.5 * ((d_demo > 0.5).float().mean() + (d_agent < 0.5).float().mean()),
            )
            record("gail/d_demo", d_demo.mean())
            record("gail/d_agent", d_agent.mean())
        return out

    def check_finite(self) -> None:
        """Raises :class:`FloatingPointError` if a step since the last call had a non-finite loss (one read)."""
        self._guard.check()

    def end_window(self, window: Mapping[str, float] | None = None) -> dict[str, float]:
        """The pools' sizes and whether the discriminator has trained (no early stop to judge)."""
        demo, agent = self.buffers.sizes
        return {
            "gail/demo_rows": float(demo),
            "gail/agent_rows": float(agent),
            "gail/trained": float(self.discriminator.trained.all()),
        }

    def checkpoint_components(self) -> dict[str, Any]:
        """What a run checkpoint holds of this learning phase (resume reads these names)."""
        return {
            "discriminator": self.discriminator,
            "disc_optimizer": self.optimizer,
            "agent_demo_buffers": self.buffers,
        }


def make_gail_learning(
    cfg: DictConfig, discriminator: GAILDiscriminator, device: torch.device
) -> GAILLearning:
    """:class:`GAILLearning` from ``reward.disc`` (``lr``, ``batch_size``, ``every``, ``capacity``, ``demo_rows``).

    ``reward.disc.threshold`` and ``min_episodes`` (DrS's head early stop) are not used.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"total_steps": 1000, "reward": {"disc": {"lr": 3e-4,
        ...     "batch_size": 64, "capacity": None, "demo_rows": 500}}})
        >>> learning = make_gail_learning(cfg, GAILDiscriminator(3, 2), torch.device("cpu"))
        >>> learning.buffers.capacity, learning.buffers.demo_capacity, learning.batch_size
        (1000, 500, 64)
    """
    from torchrl_drs.buffers import DEFAULT_CAPACITY

    dcfg = cfg.reward.disc
    capacity = int(dcfg.get("capacity") or min(DEFAULT_CAPACITY, int(cfg.total_steps)))
    buffers = AgentDemoBuffers(
        capacity, demo_capacity=int(dcfg.get("demo_rows") or 200_000), device=device
    )
    return GAILLearning.build(
        discriminator,
        buffers,
        lr=dcfg.lr,
        batch_size=dcfg.batch_size,
        every=dcfg.get("every", 1),  # checked, not truncated
    )
