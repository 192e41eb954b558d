"""Diagnostics of a learned DrS reward: saturated heads, demo signatures, rising rewards.

Small batched functions over a :class:`~torchrl_drs.StageDiscriminator` and the
states it rewards; ``drs-inspect`` (:mod:`torchrl_drs.inspection`) puts them
together for a reward artifact.

- :func:`head_saturation`: where a head's reward term sits at its floor
  (``tanh(D_k) ~ -1``): the learned reward is flat there and gives no gradient.
- :func:`head_logit_range`: the smallest and largest logit of each head.
- :func:`head_accuracy`: each head's accuracy on its own success / failure states.
- :func:`first_row_separability`: can a fresh discriminator tell the demos' first
  states from the agent's? If it can, the demos carry a signature (saturated
  commands, a constant dimension...) that a head may learn instead of task progress.
- :func:`reward_rises`: the share of episodes whose reward goes up with time
  (Kendall's tau with the step index), optionally within a stage.
- :func:`warn_if_flat`: the one-line warning of a head saturated while no episode
  passed its stage; :class:`FrozenRewardMonitor` logs saturation per window in a
  reuse run (the learning phase logs it from its stage buffers).
- :func:`first_rows`, :func:`episodes_padded`: from a flat demo TensorDict
  (an ``"episode"`` column, rows of an episode contiguous and in time order) to
  per-episode rows.
"""

from __future__ import annotations

import contextlib
import math
import sys
from collections.abc import Mapping, Sequence

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import ReplayBuffer

from torchrl_drs.modules import StageDiscriminator

__all__ = [
    "FrozenRewardMonitor",
    "episodes_padded",
    "first_row_separability",
    "first_rows",
    "head_accuracy",
    "head_logit_range",
    "head_saturation",
    "kendall_tau_with_time",
    "passed_stage",
    "reward_rises",
    "run_draws_kept",
    "warn_if_flat",
]


def _flat(disc: StageDiscriminator, obs: torch.Tensor, stage: torch.Tensor | None):
    obs = obs.reshape(-1, obs.shape[-1])
    if stage is None:
        return obs, None
    stage = stage.reshape(-1).long()
    if stage.numel() != obs.shape[0]:
        raise ValueError(
            f"stage has {stage.numel()} entries for {obs.shape[0]} observations; expected one "
            "stage per observation ([N] or [N, 1])."
        )
    return obs, stage.to(obs.device)


def _stage_mask(stage: torch.Tensor | None, n: int, n_stages: int, device) -> torch.Tensor:
    """``[N, K]``: where head ``k`` is evaluated (every state, or the states at stage ``k``)."""
    if stage is None:
        return torch.ones(n, n_stages, dtype=torch.bool, device=device)
    return stage.unsqueeze(-1) == torch.arange(n_stages, device=device)


def head_saturation(
    disc: StageDiscriminator,
    obs: torch.Tensor,
    stage: torch.Tensor | None = None,
    tol: float = 0.01,
) -> torch.Tensor:
    """Per head, the share of next states where its reward term is saturated at the floor.

    The DrS reward of a state at stage ``k`` is ``(3k + h_k) / (3K) - 2`` with
    ``h_k = tanh(D_k(s'))`` for a trained head (``0`` for an untrained one, see
    :func:`~torchrl_drs.stage_reward`). Head ``k`` is *saturated* on a state when
    ``h_k < -1 + tol``: the reward sits at its stage band's floor, where it is flat
    and gives a policy no gradient. An untrained head's term is ``0``, never saturated.

    Args:
        disc (StageDiscriminator): the heads (only read).
        obs (torch.Tensor): next observations ``[..., obs_dim]``.
        stage (torch.Tensor, optional): their stages (``[...]`` or ``[..., 1]``). When
            given, head ``k`` is judged only on the states at stage ``k`` (the term the
            reward uses there), NaN where no state is at stage ``k``; otherwise on all.
        tol (float): saturation tolerance on ``tanh(D_k)``. Defaults to ``0.01``
            (``|D_k| > 2.65``).

    Returns:
        float ``[K]``, shares in ``[0, 1]`` (NaN for a head with no state to judge).

    Examples:
        >>> import torch
        >>> disc = StageDiscriminator(obs_dim=2, n_stages=2).mark_all_trained()
        >>> state = disc.state_dict()
        >>> state["bias2"][0] = -50.0  # head 0 very negative everywhere
        >>> state["weight2"][0] = 0.0
        >>> _ = disc.load_state_dict(state)
        >>> obs, stage = torch.randn(6, 2), torch.tensor([0, 0, 0, 0, 2, 2])
        >>> head_saturation(disc, obs)[0]
        tensor(1.)
        >>> head_saturation(disc, obs, stage)  # no state at stage 1: NaN
        tensor([1., nan])
    """
    obs, stage = _flat(disc, obs, stage)
    with torch.no_grad():
        h = torch.tanh(disc.logits(obs.to(disc.device))).to(obs.device, torch.float32)
    h = torch.where(disc.trained.to(obs.device), h, torch.zeros_like(h))
    mask = _stage_mask(stage, obs.shape[0], disc.n_stages, obs.device)
    saturated = (h < -1.0 + tol) & mask
    return saturated.sum(0).float() / mask.sum(0).float()  # 0 / 0 = NaN


def run_draws_kept(device: torch.device) -> contextlib.AbstractContextManager:
    """A context whose random draws leave the run's (CPU and ``device``'s) RNG states as they were.

    For diagnostics that sample inside a seeded run: a seeded run gives the same
    numbers with or without them.

    Examples:
        >>> _ = torch.manual_seed(0)
        >>> with run_draws_kept(torch.device("cpu")):
        ...     _ = torch.rand(3)
        >>> torch.equal(torch.rand(1), torch.manual_seed(0) and torch.rand(1))
        True
    """
    return torch.random.fork_rng(devices=[device.index or 0] if device.type == "cuda" else [])


def passed_stage(window: Mapping[str, float], k: int) -> float:
    """The share of a logging window's training episodes that passed stage ``k`` (NaN if not logged).

    Passing stage ``k`` is reaching stage ``k + 1``: the window's ``train/reach_<name>``
    entries in stage order, then ``train/success_rate`` for the last stage.

    Examples:
        >>> w = {"train/reach_grasped": 0.5, "train/success_rate": 0.1}
        >>> passed_stage(w, 0), passed_stage(w, 1)
        (0.5, 0.1)
    """
    passed = [key for key in window if key.startswith("train/reach_")] + ["train/success_rate"]
    return window.get(passed[k], math.nan) if k < len(passed) else math.nan


def warn_if_flat(k: int, share: float, passed: float, whose: str, warned: set[int]) -> None:
    """Prints, once per head (``warned`` remembers), that head ``k`` is saturated while nothing passed its stage.

    Fires when ``share`` (:func:`head_saturation` of the agent's states) is above 0.9
    and ``passed`` (the share of the window's episodes that passed stage ``k``) is 0:
    the flat-reward regime, where the reward gives the policy no gradient towards the
    next stage and only exploration can get it there.

    Examples:
        >>> warned = set()
        >>> warn_if_flat(0, 0.95, 0.0, "discriminator head", warned)  # prints to stderr
        >>> warned
        {0}
    """
    if share > 0.9 and passed == 0.0 and k not in warned:
        warned.add(k)
        print(
            f"[drs] warning: {whose} {k} is saturated: its reward term is at the floor on "
            f"{share:.0%} of the agent's states while no episode of this window passed "
            f"stage {k}. The learned reward is flat there (no gradient towards the next "
            "stage) until the agent reaches it by exploration; common early in a run, a "
            "problem if it persists (drs-inspect shows where).",
            file=sys.stderr,
        )


class FrozenRewardMonitor:
    """Per logging window of a reuse run: each frozen head's saturation on the agent's states at its stage.

    The learning phase logs ``disc/saturated_head<k>`` from its stage buffers; a reuse
    run has none, so this samples ``n`` stored transitions from the agent's replay
    buffer (its storage, not its sample-time transforms, and with the run's random
    draws left alone) and logs ``reward/saturated_head<k>``: the share of those whose
    next state is at stage ``k`` on which head ``k``'s term is at its floor
    (:func:`head_saturation`; NaN when none is at stage ``k``). The
    :func:`warn_if_flat` warning fires as in the learning phase.

    Args:
        discriminator (StageDiscriminator): the frozen heads.
        replay_buffer (ReplayBuffer): the agent's buffer, holding ``("next",
            "observation")`` and ``("next", "stage")``.
        n (int): transitions sampled per window. Defaults to ``1024``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage
        >>> disc = StageDiscriminator(obs_dim=2, n_stages=1).mark_all_trained()
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(8))
        >>> _ = rb.extend(TensorDict(next=TensorDict(observation=torch.zeros(8, 2),
        ...     stage=torch.zeros(8, 1, dtype=torch.long), batch_size=[8]), batch_size=[8]))
        >>> FrozenRewardMonitor(disc, rb).end_window({"train/success_rate": 0.0})
        {'reward/saturated_head0': 0.0}
    """

    def __init__(
        self, discriminator: StageDiscriminator, replay_buffer: ReplayBuffer, n: int = 1024
    ) -> None:
        self.discriminator = discriminator
        self.replay_buffer = replay_buffer
        self.n = n
        self._warned: set[int] = set()

    def end_window(self, window: Mapping[str, float] | None = None) -> dict[str, float]:
        """The window's ``reward/saturated_head<k>``; warns on a flat head (see the class docstring)."""
        storage = self.replay_buffer.storage
        size = len(storage)
        if size == 0:
            return {}
        with run_draws_kept(self.discriminator.device):
            rows = storage.get(torch.randint(size, (min(self.n, size),)))
        shares = head_saturation(
            self.discriminator, rows["next", "observation"], rows["next", "stage"]
        )
        out = {}
        for k, share in enumerate(shares.tolist()):
            out[f"reward/saturated_head{k}"] = share
            warn_if_flat(
                k, share, passed_stage(window or {}, k), "frozen reward head", self._warned
            )
        return out


def head_logit_range(
    disc: StageDiscriminator, obs: torch.Tensor, stage: torch.Tensor | None = None
) -> torch.Tensor:
    """Per head, the smallest and largest logit ``D_k`` on the given next states.

    Args:
        disc (StageDiscriminator): the heads (only read; untrained heads included).
        obs (torch.Tensor): next observations ``[..., obs_dim]``.
        stage (torch.Tensor, optional): their stages; when given, head ``k`` is
            evaluated only on the states at stage ``k`` (NaN where there is none).

    Returns:
        float ``[K, 2]``: ``(min, max)`` per head.

    Examples:
        >>> import torch
        >>> disc = StageDiscriminator(obs_dim=2, n_stages=2)
        >>> state = disc.state_dict()
        >>> state["weight2"][:] = 0.0
        >>> state["bias2"][:, 0] = torch.tensor([-3.0, 4.0])
        >>> _ = disc.load_state_dict(state)
        >>> head_logit_range(disc, torch.randn(5, 2))
        tensor([[-3., -3.],
                [ 4.,  4.]])
        >>> head_logit_range(disc, torch.randn(2, 2), torch.tensor([0, 0]))[1]
        tensor([nan, nan])
    """
    obs, stage = _flat(disc, obs, stage)
    with torch.no_grad():
        logits = disc.logits(obs.to(disc.device)).to(obs.device, torch.float32)
    if obs.shape[0] == 0:
        return torch.full((disc.n_stages, 2), math.nan, device=obs.device)
    mask = _stage_mask(stage, obs.shape[0], disc.n_stages, obs.device)
    inf = torch.full_like(logits, math.inf)
    lo = torch.where(mask, logits, inf).amin(0)
    hi = torch.where(mask, logits, -inf).amax(0)
    out = torch.stack([lo, hi], -1)
    return torch.where(mask.any(0).unsqueeze(-1), out, torch.full_like(out, math.nan))


def head_accuracy(
    disc: StageDiscriminator, success_obs: torch.Tensor, failure_obs: torch.Tensor
) -> torch.Tensor:
    """Per head, the balanced accuracy on its own success and failure next states.

    Head ``k`` is right on a success state of its own when ``D_k > 0`` and on a failure
    state when ``D_k < 0``; the accuracy is the mean of the two rates, the number
    :class:`~torchrl_drs.DiscriminatorLoss` reports as ``accuracy_per_head``. That
    loss cannot be reused as is on a reward artifact: it reports NaN for heads marked
    ``done`` (every head of a frozen artifact) and needs as many failure as success
    states per head; this function ignores ``done`` and takes any counts.

    Args:
        disc (StageDiscriminator): the heads (only read).
        success_obs (torch.Tensor): ``[K, N, obs_dim]``, row ``k`` = success states of head ``k``.
        failure_obs (torch.Tensor): ``[K, M, obs_dim]``, failure states of head ``k``.

    Returns:
        float ``[K]`` (NaN where ``N`` or ``M`` is 0).

    Examples:
        >>> import torch
        >>> disc = StageDiscriminator(obs_dim=1, n_stages=2)
        >>> state = disc.state_dict()
        >>> state["weight2"][:] = 0.0
        >>> state["bias2"][:, 0] = torch.tensor([1.0, -1.0])  # head 0: "success", head 1: "failure"
        >>> _ = disc.load_state_dict(state)
        >>> head_accuracy(disc, torch.zeros(2, 4, 1), torch.zeros(2, 3, 1))
        tensor([0.5000, 0.5000])
    """
    with torch.no_grad():
        s = disc.logits_per_head(success_obs.to(disc.device)).float()
        f = disc.logits_per_head(failure_obs.to(disc.device)).float()
    return 0.5 * ((s > 0).float().mean(-1) + (f < 0).float().mean(-1))


def _episode_layout(episode: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, int]:
    """``(episode index 0..E-1, step within the episode, E)`` of each row (contiguous episodes)."""
    episode = episode.reshape(-1)
    if episode.numel() == 0:
        return episode.long(), episode.long(), 0
    _, index, counts = torch.unique_consecutive(episode, return_inverse=True, return_counts=True)
    starts = counts.cumsum(0) - counts
    step = torch.arange(episode.numel(), device=episode.device) - starts[index]
    return index, step, counts.numel()


def first_rows(td: TensorDictBase, key: NestedKey = ("next", "observation")) -> torch.Tensor:
    """Each episode's first row of ``key`` in a flat demo TensorDict.

    The TensorDict has one row per transition and an ``"episode"`` column, the rows
    of an episode contiguous and in time order (what ``drs-demos`` and
    :func:`~torchrl_drs.demos.load_maniskill_demos` give). With the default key it is
    the first *next* observation of each episode: the state after the first action.

    Returns:
        ``[E, ...]``, one row per episode in file order.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"episode": torch.tensor([0, 0, 1, 1, 1, 5]),
        ...     ("next", "observation"): torch.arange(6.0).unsqueeze(-1)}, batch_size=[6])
        >>> first_rows(td).squeeze(-1)
        tensor([0., 2., 5.])
    """
    episode = td.get("episode").reshape(-1)
    first = torch.ones_like(episode, dtype=torch.bool)
    first[1:] = episode[1:] != episode[:-1]
    return td.get(key)[first]


def episodes_padded(
    values: torch.Tensor, episode: torch.Tensor, fill: float = math.nan
) -> torch.Tensor:
    """Flat per-row values ``[N, ...]`` -> ``[E, T_max, ...]``, one row per episode, padded.

    Args:
        values (torch.Tensor): ``[N, ...]``, one entry per transition.
        episode (torch.Tensor): ``[N]`` (or ``[N, 1]``) episode ids, the rows of an
            episode contiguous and in time order.
        fill (float): the padding value. Defaults to NaN (for a float result).

    Examples:
        >>> import torch
        >>> episodes_padded(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([7, 7, 9]))
        tensor([[1., 2.],
                [3., nan]])
        >>> episodes_padded(torch.tensor([1, 2, 3]), torch.tensor([7, 7, 9]), fill=-1)
        tensor([[ 1,  2],
                [ 3, -1]])
    """
    index, step, n_episodes = _episode_layout(episode)
    t_max = int(step.max()) + 1 if step.numel() else 0
    out = values.new_full((n_episodes, t_max, *values.shape[1:]), fill)
    out[index, step] = values
    return out


def _as_padded(rows: torch.Tensor | Sequence[torch.Tensor], fill: float) -> torch.Tensor:
    if isinstance(rows, torch.Tensor):
        return rows if rows.ndim == 2 else rows.reshape(rows.shape[0], -1)
    rows = [torch.as_tensor(r).reshape(-1) for r in rows]
    if not rows:
        return torch.zeros(0, 0)
    return torch.nn.utils.rnn.pad_sequence(rows, batch_first=True, padding_value=fill)


def kendall_tau_with_time(
    rewards: torch.Tensor | Sequence[torch.Tensor],
    stages: torch.Tensor | Sequence[torch.Tensor] | None = None,
    at_stage: int | None = None,
) -> torch.Tensor:
    """Per episode, Kendall's tau-a between the reward and the step index, over chosen pairs.

    Over the pairs of steps ``i < j`` of an episode that are counted (both rewards
    finite; with ``stages``, both steps at the same stage; with ``at_stage``, both at
    that stage), ``tau = (#{r_j > r_i} - #{r_j < r_i}) / #pairs``: ``1`` when the
    reward never goes down and rises at least once between every counted pair, ``-1``
    when it always falls, ``0`` when it is flat (ties count for neither side).

    Args:
        rewards: ``[E, T]`` (NaN = padding) or a list of ``E`` 1-D tensors (ragged).
        stages: the stages of the same steps, same layout (``-1`` or anything at NaN
            rewards is ignored); ``None``: every pair counts.
        at_stage (int, optional): with ``stages``, count only pairs at this stage.

    Returns:
        float ``[E]``; NaN for an episode without a counted pair.

    Examples:
        >>> import torch
        >>> kendall_tau_with_time([torch.tensor([0.0, 1.0, 2.0]), torch.tensor([2.0, 2.0]),
        ...                        torch.tensor([3.0, 1.0, 2.0]), torch.tensor([5.0])])
        tensor([ 1.0000,  0.0000, -0.3333,     nan])
        >>> r, s = torch.tensor([[0.0, -1.0, 3.0, 2.0]]), torch.tensor([[0, 0, 1, 1]])
        >>> kendall_tau_with_time(r), kendall_tau_with_time(r, s)  # rising overall, falling per stage
        (tensor([0.3333]), tensor([-1.]))
    """
    r = _as_padded(rewards, math.nan).float()
    valid = torch.isfinite(r)
    n_steps = r.shape[1]
    later = torch.ones(n_steps, n_steps, dtype=torch.bool, device=r.device).triu(1)  # i < j
    pairs = later & valid.unsqueeze(-1) & valid.unsqueeze(-2)  # [E, T, T]
    if stages is not None:
        s = _as_padded(stages, -1).long().to(r.device)
        if s.shape != r.shape:
            raise ValueError(
                f"kendall_tau_with_time: stages have shape {tuple(s.shape)}, rewards {tuple(r.shape)}."
            )
        pairs &= s.unsqueeze(-1) == s.unsqueeze(-2)
        if at_stage is not None:
            pairs &= (s == at_stage).unsqueeze(-1)
    elif at_stage is not None:
        raise ValueError("kendall_tau_with_time: at_stage needs stages.")
    diff = torch.nan_to_num(r.unsqueeze(-2) - r.unsqueeze(-1))  # [E, i, j] = r_j - r_i
    sign = torch.sign(diff) * pairs
    count = pairs.sum((-1, -2)).float()
    return sign.sum((-1, -2)) / count  # 0 / 0 = NaN


def reward_rises(
    rewards_per_episode: torch.Tensor | Sequence[torch.Tensor],
    stages_per_episode: torch.Tensor | Sequence[torch.Tensor] | None = None,
    at_stage: int | None = None,
) -> float:
    """The share of episodes whose reward rises with time: Kendall's tau with the step > 0.

    For each episode, :func:`kendall_tau_with_time` compares every pair of its steps
    ``i < j`` (with ``stages_per_episode``: only pairs at the same stage, so the jumps
    between stage bands do not count and what is measured is the discriminator's term;
    with ``at_stage``: only pairs at that stage). The episode *rises* when strictly
    more of those pairs go up than go down (``tau > 0``): a flat reward (all ties) does
    not rise. Episodes without a counted pair are left out of the share.

    Args:
        rewards_per_episode: ``[E, T]`` (NaN = padding) or a list of ``E`` 1-D tensors.
        stages_per_episode: optional, the steps' stages in the same layout.
        at_stage (int, optional): with stages, judge only the steps at this stage.

    Returns:
        a float in ``[0, 1]``; NaN when no episode has a counted pair.

    Examples:
        >>> import torch
        >>> reward_rises([torch.tensor([-2.1, -2.0, -1.5]), torch.tensor([-2.0, -2.0, -2.0]),
        ...               torch.tensor([-1.8, -1.9])])
        0.3333333432674408
        >>> r = torch.tensor([[-2.1, -2.0, -1.7, -1.8]]); s = torch.tensor([[0, 0, 1, 1]])
        >>> reward_rises(r, s, at_stage=0), reward_rises(r, s, at_stage=1), reward_rises(r, s, at_stage=2)
        (1.0, 0.0, nan)
    """
    tau = kendall_tau_with_time(rewards_per_episode, stages_per_episode, at_stage)
    counted = ~torch.isnan(tau)
    if not bool(counted.any()):
        return math.nan
    return float((tau[counted] > 0).float().mean())


def first_row_separability(
    demo_first_rows: torch.Tensor,
    agent_first_rows: torch.Tensor,
    *,
    steps: int = 300,
    hidden: int = 32,
    seed: int = 0,
    lr: float = 1e-2,
    folds: int = 5,
) -> float:
    """Held-out accuracy of a fresh one-head discriminator telling demo first states from the agent's.

    Trains a one-head :class:`~torchrl_drs.StageDiscriminator` (the DrS architecture:
    ``Linear -> Sigmoid -> Linear``, hidden width ``hidden``, no input normalisation)
    with full-batch Adam for ``steps`` steps on the balanced binary cross-entropy
    (demo = 1, agent = 0, each class weighted half, as
    :class:`~torchrl_drs.DiscriminatorLoss` does), and returns its *balanced* accuracy
    (the mean of the two per-class rates) on rows it was not trained on.

    The train/test split is a stratified ``folds``-fold cross-validation: each set is
    shuffled and dealt into ``folds`` parts, one fresh head per fold is trained on the
    other parts, and every row is scored once, by the head that did not see it (the
    heads are trained side by side as the ``folds`` heads of one discriminator; each has
    its own parameters and loss). With the 20 demos of a small demo set a single 30 %
    hold-out tests 6 demos and its number swings by +-0.1 between seeds; the folds use
    every row.

    The learning rate is ``1e-2`` by default, not DrS's ``3e-4``: at ``3e-4`` a fresh
    head barely moves in 300 full-batch steps, so the measure would understate how
    separable the sets are; ``1e-2`` reaches the Bayes accuracy of the tests' shifted
    Gaussians within 300 steps.

    Reading it: near ``0.5``, the demos' first states carry no signature a head could
    learn instead of task progress; near ``1.0``, they do (a scripted demonstrator's
    saturated first command, a constant dimension...), and a head may learn "is this a
    demo" from it. First next-states are the probe because neither the agent nor the
    demonstrator has made progress yet.

    Args:
        demo_first_rows (torch.Tensor): ``[N_demo, obs_dim]`` (:func:`first_rows`).
        agent_first_rows (torch.Tensor): ``[N_agent, obs_dim]``, e.g. the next
            observations after one random action.
        steps (int): optimiser steps. Defaults to ``300``.
        hidden (int): the head's width. Defaults to ``32`` (DrS's).
        seed (int): seed of the folds and of the initialisation (the global RNG is
            left as it was). Defaults to ``0``.
        lr (float): Adam's learning rate. Defaults to ``1e-2``.
        folds (int): cross-validation folds, at most the size of the smaller set.
            Defaults to ``5``.

    Returns:
        the held-out balanced accuracy, in ``[0, 1]``.

    Examples:
        >>> import torch
        >>> g = torch.Generator().manual_seed(0)
        >>> demo = torch.randn(200, 4, generator=g) + torch.tensor([0, 0, 0, 5.0])  # a shifted dimension
        >>> agent = torch.randn(200, 4, generator=g)
        >>> first_row_separability(demo, agent) > 0.9
        True
    """
    demo = demo_first_rows.reshape(-1, demo_first_rows.shape[-1]).float().cpu()
    agent = agent_first_rows.reshape(-1, agent_first_rows.shape[-1]).float().cpu()
    if demo.shape[-1] != agent.shape[-1]:
        raise ValueError(
            f"first_row_separability: demo rows have {demo.shape[-1]} features, agent rows "
            f"{agent.shape[-1]}."
        )
    for name, x in (("demo", demo), ("agent", agent)):
        if x.shape[0] < 2:
            raise ValueError(
                f"first_row_separability: need at least 2 {name} rows (one to train on, one "
                f"to test), got {x.shape[0]}."
            )
    if folds < 2:
        raise ValueError(f"first_row_separability: folds must be >= 2, got {folds}.")
    n_folds = min(folds, demo.shape[0], agent.shape[0])
    gen = torch.Generator().manual_seed(seed)

    def fold_of(n: int) -> torch.Tensor:  # [n, F]: True where the row is held out by head f
        fold = torch.empty(n, dtype=torch.long)
        fold[torch.randperm(n, generator=gen)] = torch.arange(n) % n_folds
        return fold.unsqueeze(-1) == torch.arange(n_folds)

    test_d, test_a = fold_of(demo.shape[0]), fold_of(agent.shape[0])
    train_d, train_a = (~test_d).float(), (~test_a).float()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        disc = StageDiscriminator(demo.shape[-1], n_folds, hidden=hidden)
    optim = torch.optim.Adam(disc.parameters(), lr=lr)
    with torch.enable_grad():
        for _ in range(steps):
            d, a = disc.logits(demo), disc.logits(agent)  # [N, F]: every head on every row
            loss_d = (F.softplus(-d) * train_d).sum(0) / train_d.sum(0)
            loss_a = (F.softplus(a) * train_a).sum(0) / train_a.sum(0)
            optim.zero_grad()
            (0.5 * (loss_d + loss_a)).sum().backward()  # heads independent: a sum of own losses
            optim.step()
    with torch.no_grad():
        d, a = disc.logits(demo), disc.logits(agent)
        right_d = ((d > 0) & test_d).sum() / demo.shape[0]  # each row is in one test fold
        right_a = ((a < 0) & test_a).sum() / agent.shape[0]
        return float(0.5 * (right_d + right_a))
