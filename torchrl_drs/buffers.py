"""Stage buffers: where finished episodes go, and how heads draw their batches."""

from __future__ import annotations

import warnings
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler

__all__ = ["StageBuffers", "proportional_counts"]

#: Rows per buffer when ``capacity=None``: the paper's learning budget (2M env
#: steps). Storage is allocated with ``torch.empty``, so the OS only commits the
#: pages that are actually written.
DEFAULT_CAPACITY = 2_000_000


def proportional_counts(sizes: list[int], n: int) -> list[int]:
    """Splits ``n`` draws over pools in proportion to their sizes, summing exactly to ``n``.

    Largest-remainder rounding; ties go to the earlier pool. Empty pools get 0.

    Examples:
        >>> proportional_counts([10, 30, 0], 8)
        [2, 6, 0]
        >>> proportional_counts([1, 1, 1], 4)
        [2, 1, 1]
    """
    total = sum(sizes)
    if total == 0:
        return [0] * len(sizes)
    exact = [n * s / total for s in sizes]
    counts = [int(e) for e in exact]
    order = sorted(range(len(sizes)), key=lambda j: (-(exact[j] - counts[j]), j))
    for j in order[: n - sum(counts)]:
        counts[j] += 1
    return counts


class StageBuffers:
    """``K + 1`` buffers ``B_0 .. B_K`` of next observations, filled by episode routing.

    When an episode ends (docs/method.md §4): if it reached stage ``K`` (success) the whole
    trajectory goes to ``B_K``; otherwise, with ``m`` its highest stage and ``t*``
    the *last* step at which stage ``m`` holds, steps ``0..t*`` go to ``B_m`` and
    the tail is dropped. Head ``k`` draws its success states from ``B_{k+1..K}``
    and its failure states from ``B_{0..k}``, each in proportion to the buffers'
    sizes.

    Routing is batched tensor code (no Python loop over envs or steps). Episodes
    that span several :meth:`extend` calls are joined per env; unfinished tails
    wait in a pending area until their episode ends.

    Each buffer is a torchrl :class:`~torchrl.data.ReplayBuffer` over a
    :class:`~torchrl.data.LazyTensorStorage` (uniform sampling with replacement).
    torchrl has no trajectory-routing buffer, hence this class.

    Args:
        n_stages (int): ``K``.
        capacity (int, optional): rows per buffer; ``None`` means
            :data:`DEFAULT_CAPACITY` (the oldest rows are overwritten beyond it).
        device (str or torch.device): where the rows are stored. Defaults to ``"cpu"``.
        observation_key (NestedKey): the observation under ``"next"``. Defaults to
            ``"observation"``.
        stage_key (NestedKey): the stage under ``"next"``. Defaults to ``"stage"``.
        done_key (NestedKey): the done flag under ``"next"``. Defaults to ``"done"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> buffers = StageBuffers(n_stages=2)
        >>> # one env, one episode of 4 steps: stages 0, 1, 0, 0 then done
        >>> td = TensorDict(next=TensorDict(
        ...     observation=torch.arange(4.0).unsqueeze(-1),
        ...     stage=torch.tensor([[0], [1], [0], [0]]),
        ...     done=torch.tensor([[False], [False], [False], [True]])), batch_size=[4])
        >>> buffers.extend(td)  # highest stage of each finished episode
        tensor([1])
        >>> buffers.sizes  # steps 0..1 went to B_1, the tail was dropped
        [0, 2, 0]
        >>> buffers.sample_failure(1, 3)["observation"].shape
        torch.Size([3, 1])
    """

    def __init__(
        self,
        n_stages: int,
        capacity: int | None = None,
        device: str | torch.device = "cpu",
        *,
        observation_key: NestedKey = "observation",
        stage_key: NestedKey = "stage",
        done_key: NestedKey = "done",
    ) -> None:
        if n_stages < 1:
            raise ValueError(f"StageBuffers: n_stages must be >= 1, got {n_stages}.")
        if capacity is not None and capacity < 1:
            raise ValueError(f"StageBuffers: capacity must be >= 1 or None, got {capacity}.")
        self.n_stages = n_stages
        self.capacity = DEFAULT_CAPACITY if capacity is None else capacity
        self.device = torch.device(device)
        self.observation_key = observation_key
        self.stage_key = stage_key
        self.done_key = done_key
        self._buffers = [self._make_buffer() for _ in range(n_stages + 1)]
        self._sizes = [0] * (n_stages + 1)  # rows per buffer, kept in step with every write
        self._written = [0] * (n_stages + 1)  # rows ever written per buffer (ring overwrites)
        self._demo_rows = 0  # demo rows added to B_K, and B_K's write count after them
        self._demo_end = 0
        self._warned_demos = False
        self._obs_dim: int | None = None
        self._n_envs: int | None = None
        self._episode_base: torch.Tensor | None = None  # [N] episodes started per env
        self._time = 0
        self._pending: dict[str, torch.Tensor] | None = None
        self._chunks: list[
            dict[str, torch.Tensor]
        ] = []  # rows of extend calls in which no episode ended
        # sample()'s draws for the last (sizes, heads with data, n): reused until a write
        self._plan: tuple[tuple, list[tuple[torch.Tensor | None, int, int]]] | None = None

    def _make_buffer(self) -> ReplayBuffer:
        return ReplayBuffer(
            storage=LazyTensorStorage(self.capacity, device=self.device),
            sampler=RandomSampler(),
        )

    # ------------------------------------------------------------------ sizes
    def held_bytes(self) -> int:
        """Bytes of the rows the buffers hold (what :meth:`state_dict` saves of them).

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> b = StageBuffers(n_stages=1)
            >>> _ = b.add_demos(TensorDict(next=TensorDict(observation=torch.ones(3, 2)), batch_size=[3]))
            >>> b.held_bytes()
            24
        """
        from torchrl_drs.replay import filled_bytes

        return sum(filled_bytes(b.storage) for b in self._buffers)

    @property
    def sizes(self) -> list[int]:
        """Rows in ``B_0 .. B_K``."""
        return list(self._sizes)

    @property
    def n_pending(self) -> int:
        """Rows of unfinished episodes waiting for their end."""
        pending = self._joined_pending()
        return 0 if pending is None else int(pending["stage"].shape[0])

    def _joined_pending(self) -> dict[str, torch.Tensor] | None:
        """The pending rows as one block (the chunks of calls in which no episode ended appended)."""
        if self._chunks:
            parts = ([self._pending] if self._pending is not None else []) + self._chunks
            self._pending = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
            self._chunks = []
        return self._pending

    def __len__(self) -> int:
        return sum(self.sizes)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_stages={self.n_stages}, sizes={self.sizes}, pending={self.n_pending})"

    # ---------------------------------------------------------------- writing
    def _put(self, j: int, obs: torch.Tensor) -> None:
        if obs.shape[0] == 0:
            return
        if self._obs_dim is None:
            self._obs_dim = int(obs.shape[-1])
        elif obs.shape[-1] != self._obs_dim:
            raise ValueError(
                f"StageBuffers: observations have {obs.shape[-1]} features, earlier ones "
                f"had {self._obs_dim}. One StageBuffers holds one observation layout."
            )
        obs = obs.to(self.device)
        self._plan = None
        self._buffers[j].extend(TensorDict(observation=obs, batch_size=obs.shape[:1]))
        self._sizes[j] = len(self._buffers[j])
        self._written[j] += int(obs.shape[0])
        if j == self.n_stages and self._demo_rows and not self._warned_demos:
            self._warn_if_demos_overwritten()

    def _warn_if_demos_overwritten(self) -> None:
        # B_K is a ring: once more than `capacity` rows followed the first demo row, the
        # oldest rows (the demos, added at the start of a run) are being overwritten
        # (the demos took write positions demo_end - demo_rows .. demo_end - 1)
        overwritten = self._written[self.n_stages] - self.capacity
        lost = min(self._demo_rows, overwritten - (self._demo_end - self._demo_rows))
        if lost <= 0:
            return
        self._warned_demos = True
        warnings.warn(
            f"StageBuffers: the top buffer B_{self.n_stages} is full (capacity "
            f"{self.capacity} rows) and new successes now overwrite the demos' rows "
            f"({lost} of {self._demo_rows} so far). The discriminator's success side then "
            "rests on the agent's own successes only. To keep the demos, give the buffers "
            "more rows (reward.disc.capacity) before the run starts.",
            RuntimeWarning,
            stacklevel=3,
        )

    def _rows(self, j: int) -> torch.Tensor:
        """The observation column of ``B_j``'s storage, ``[capacity, obs_dim]`` (rows ``>= sizes[j]`` unwritten).

        Gathering rows from this tensor directly skips the TensorDict that
        ``storage[index]`` builds around every draw (torchrl has no public accessor for
        a storage's column; ``_storage`` is the TensorDict the storage allocated once).
        """
        return self._buffers[j].storage._storage.get("observation")

    def add_demos(self, td: TensorDictBase) -> int:
        """Puts demonstrations' ``("next", observation_key)`` rows into the top buffer ``B_K``.

        Returns:
            the number of rows added.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> buffers = StageBuffers(n_stages=1)
            >>> buffers.add_demos(TensorDict(next=TensorDict(observation=torch.zeros(5, 3)), batch_size=[5]))
            5
            >>> buffers.sizes
            [0, 5]
        """
        obs = td.get(("next", self.observation_key), None)
        if obs is None:
            raise KeyError(
                f"StageBuffers.add_demos: demos need ('next', {self.observation_key!r}); "
                f"got keys {sorted(map(str, td.keys(True, True)))}."
            )
        obs = obs.reshape(-1, obs.shape[-1])
        self._put(self.n_stages, obs)
        self._demo_rows += int(obs.shape[0])
        self._demo_end = self._written[self.n_stages]  # rows written to B_K up to the last demo
        return int(obs.shape[0])

    def extend(self, td: TensorDictBase) -> torch.Tensor:
        """Routes every episode that ends in ``td``; keeps unfinished tails for later.

        Args:
            td (TensorDictBase): collector output of batch shape ``[T]`` (one env) or
                ``[num_envs, T]``, with ``("next", observation_key)``,
                ``("next", stage_key)`` and ``("next", done_key)``. Successive calls
                must keep the same env layout.

        Returns:
            the highest stage of each episode that finished in this call (int64
            ``[n_finished]``), e.g. to feed a :class:`~torchrl_drs.HeadEarlyStop`.
        """
        if td.ndim == 1:
            td = td.unsqueeze(0)
        if td.ndim != 2:
            raise ValueError(
                f"StageBuffers.extend: expected batch shape [T] or [num_envs, T], got "
                f"{tuple(td.batch_size)}. Flatten extra dims into num_envs first."
            )
        n_envs, horizon = td.batch_size
        keys = {"observation": self.observation_key, "stage": self.stage_key, "done": self.done_key}
        vals = {}
        for name, key in keys.items():
            v = td.get(("next", key), None)
            if v is None:
                raise KeyError(
                    f"StageBuffers.extend: ('next', {key!r}) is missing; expected collector "
                    f"output with ('next', {self.observation_key!r}), ('next', {self.stage_key!r}), "
                    f"('next', {self.done_key!r})."
                )
            vals[name] = v
        if self._n_envs is None:
            self._n_envs = n_envs
            self._episode_base = torch.zeros(n_envs, dtype=torch.long)
        elif n_envs != self._n_envs:
            raise ValueError(
                f"StageBuffers.extend: got {n_envs} envs, earlier calls had {self._n_envs}. "
                "Use one StageBuffers per env layout (batch [num_envs, T])."
            )
        obs = vals["observation"].reshape(n_envs, horizon, -1)
        stage = vals["stage"].reshape(n_envs, horizon).long().cpu()
        done = vals["done"].reshape(n_envs, horizon).bool().cpu()
        if stage.numel():
            low, high = (int(v) for v in torch.aminmax(stage))
            if low < 0 or high > self.n_stages:
                raise ValueError(
                    f"StageBuffers.extend: stage values must be in 0..{self.n_stages}, got "
                    f"[{low}, {high}]."
                )

        # Episode id of every step: a per-env counter of episodes already started
        # plus the number of dones strictly before the step; unique across envs.
        done_l = done.long()
        episode = self._episode_base[:, None] + done_l.cumsum(1) - done_l
        self._episode_base = self._episode_base + done_l.sum(1)
        episode = episode * n_envs + torch.arange(n_envs)[:, None]
        time = (self._time + torch.arange(horizon)).expand(n_envs, horizon)
        self._time += horizon

        rows = {
            "observation": obs.reshape(n_envs * horizon, -1).to(self.device),
            "stage": stage.reshape(-1),
            "episode": episode.reshape(-1),
            "time": time.reshape(-1),
        }
        if not bool(done.any()):  # no episode ends here: the rows wait, joined when one does
            # copies: the observation and stage may be views of the caller's batch
            self._chunks.append({k: v.clone() for k, v in rows.items()})
            return torch.zeros(0, dtype=torch.long)
        pending = self._joined_pending()
        if pending is not None:
            rows = {k: torch.cat([pending[k], v]) for k, v in rows.items()}
        finished_ids = episode[done]
        finished = torch.isin(rows["episode"], finished_ids)
        self._pending = {k: v[~finished] for k, v in rows.items()}

        ep_obs = rows["observation"][finished]
        ep_stage = rows["stage"][finished]
        ep_time = rows["time"][finished]
        ids, inverse = torch.unique(rows["episode"][finished], return_inverse=True)
        n_ep = ids.shape[0]
        highest = torch.zeros(n_ep, dtype=torch.long).scatter_reduce(
            0, inverse, ep_stage, reduce="amax", include_self=False
        )
        m = highest[inverse]
        at_top = torch.where(ep_stage == m, ep_time, torch.full_like(ep_time, -1))
        t_star = torch.full((n_ep,), -1, dtype=torch.long).scatter_reduce(
            0, inverse, at_top, reduce="amax", include_self=True
        )
        keep = (m == self.n_stages) | (ep_time <= t_star[inverse])
        for j in range(self.n_stages + 1):
            self._put(j, ep_obs[keep & (m == j)])
        return highest

    def drop_pending(self) -> int:
        """Forgets the rows of unfinished episodes (e.g. after a resume, when the envs restart).

        Returns:
            the number of rows dropped.
        """
        n = self.n_pending
        self._pending, self._chunks = None, []
        return n

    # --------------------------------------------------------------- sampling
    def _draw(
        self, pools: range, n: int, sizes: list[int], what: str, k: int
    ) -> list[torch.Tensor]:
        """``n`` rows drawn uniformly with replacement from the pools, each in proportion to its size.

        Returns the per-pool parts (to concatenate), drawn pool after pool: one
        ``torch.randint`` per non-empty pool, gathered from the storage's column.
        """
        return [
            self._rows(j).index_select(0, torch.randint(size, (c,), device=self.device))
            for j, c, size in self._draws(pools, n, sizes, what, k)
        ]

    def _draws(
        self, pools: range, n: int, sizes: list[int], what: str, k: int
    ) -> list[tuple[int, int, int]]:
        """``(pool, count, pool size)`` of :meth:`_draw`, for the pools that get a draw."""
        pool_sizes = [sizes[j] for j in pools]
        if sum(pool_sizes) == 0:
            raise RuntimeError(
                f"StageBuffers: no {what} data for head {k} yet (buffers "
                f"{list(pools)} are empty). Add demos or collect more episodes; "
                "DiscriminatorLoss skips such heads when fed by StageBuffers.sample."
            )
        counts = proportional_counts(pool_sizes, n)
        return [(j, c, size) for j, c, size in zip(pools, counts, pool_sizes, strict=True) if c]

    def _check_head(self, k: int) -> None:
        if not 0 <= k < self.n_stages:
            raise IndexError(
                f"StageBuffers: head index must be in 0..{self.n_stages - 1}, got {k}."
            )

    def _success_pools(self, k: int) -> range:
        return range(k + 1, self.n_stages + 1)

    def _failure_pools(self, k: int) -> range:
        return range(0, k + 1)

    def sample_success(self, k: int, n: int) -> TensorDict:
        """Exactly ``n`` success states for head ``k``, from ``B_{k+1..K}`` by size.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> buffers = StageBuffers(n_stages=1)
            >>> _ = buffers.add_demos(TensorDict(next=TensorDict(observation=torch.ones(3, 2)), batch_size=[3]))
            >>> buffers.sample_success(0, 5)["observation"].shape
            torch.Size([5, 2])
        """
        self._check_head(k)
        obs = torch.cat(self._draw(self._success_pools(k), n, self._sizes, "success", k))
        return TensorDict(observation=obs, batch_size=[n], device=self.device)

    def sample_failure(self, k: int, n: int) -> TensorDict:
        """Exactly ``n`` failure states for head ``k``, from ``B_{0..k}`` by size."""
        self._check_head(k)
        obs = torch.cat(self._draw(self._failure_pools(k), n, self._sizes, "failure", k))
        return TensorDict(observation=obs, batch_size=[n], device=self.device)

    def has_data(self) -> torch.Tensor:
        """Bool ``[K]``: head ``k`` has both success and failure states.

        Examples:
            >>> StageBuffers(n_stages=2).has_data()
            tensor([False, False])
        """
        return torch.tensor(self._has_data(self._sizes))

    def _has_data(self, sizes: list[int]) -> list[bool]:
        return [sum(sizes[k + 1 :]) > 0 and sum(sizes[: k + 1]) > 0 for k in range(self.n_stages)]

    def sample(self, n: int, has_data: torch.Tensor | None = None) -> TensorDict:
        """A :class:`~torchrl_drs.DiscriminatorLoss` batch: ``n`` success and failure states per head.

        The draws are those of :meth:`sample_success` then :meth:`sample_failure` for
        each head in turn (the same random numbers), gathered straight from the
        storages and joined in one concatenation.

        Args:
            n (int): success states and failure states per head.
            has_data (torch.Tensor, optional): :meth:`has_data`, when the caller has
                just computed it (nothing was written since); computed here otherwise.

        Returns:
            TensorDict of batch size ``[K, n]`` with ``("success", "observation")``,
            ``("failure", "observation")`` (on :attr:`device`) and ``"has_data"`` (on the
            CPU, where the loss decides which heads take a step); a head without data
            gets zero rows and ``has_data=False``.
        """
        if self._obs_dim is None:
            raise RuntimeError("StageBuffers.sample: all buffers are empty; nothing to sample.")
        has = self.has_data() if has_data is None else has_data
        heads = has.tolist()
        key = (tuple(self._sizes), tuple(heads), n)
        if self._plan is None or self._plan[0] != key:
            self._plan = (key, self._sample_plan(n, heads))
        zeros = None
        parts: list[torch.Tensor] = []  # per head: n success rows, then n failure rows
        for rows, size, c in self._plan[1]:
            if rows is None:  # a head without data: padding
                if zeros is None:
                    zeros = torch.zeros(n, self._obs_dim, device=self.device)
                parts.append(zeros)
            else:
                # index_select: the same rows as rows[idx], ~40% faster per call on the CPU
                parts.append(rows.index_select(0, torch.randint(size, (c,), device=self.device)))
        obs = torch.cat(parts).view(self.n_stages, 2, n, self._obs_dim)
        batch = [self.n_stages, n]
        return TensorDict(
            success=TensorDict(observation=obs[:, 0], batch_size=batch),
            failure=TensorDict(observation=obs[:, 1], batch_size=batch),
            # on the host: which heads take a step is decided there (no sync per step)
            has_data=has.unsqueeze(-1).expand(*batch),
            batch_size=batch,
        )

    def _sample_plan(self, n: int, heads: list[bool]) -> list[tuple[torch.Tensor | None, int, int]]:
        """:meth:`sample`'s draws in order: ``(storage column, pool size, count)``, ``None`` for padding.

        The order is :meth:`sample_success` then :meth:`sample_failure` per head (the same
        random numbers); it only changes when a buffer's size does, so :meth:`sample`
        keeps it until the next write (a sample is drawn for every update, buffers grow
        once per collected batch at most).
        """
        sizes, plan = self._sizes, []
        for k, ok in enumerate(heads):
            if not ok:
                plan += [(None, 0, n), (None, 0, n)]
                continue
            for pools, what in (
                (self._success_pools(k), "success"),
                (self._failure_pools(k), "failure"),
            ):
                plan += [
                    (self._rows(j), size, c) for j, c, size in self._draws(pools, n, sizes, what, k)
                ]
        return plan

    # ------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue: rows, write cursors, pending tails, counters.

        Plain tensors and ints only, so it round-trips through
        ``torch.save`` / ``torch.load(weights_only=True)``.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> a = StageBuffers(n_stages=1)
            >>> _ = a.add_demos(TensorDict(next=TensorDict(observation=torch.ones(3, 2)), batch_size=[3]))
            >>> b = StageBuffers(n_stages=1)
            >>> b.load_state_dict(a.state_dict())
            >>> b.sizes
            [0, 3]
        """
        rows = []
        cursors = []
        for b in self._buffers:
            n = len(b)
            rows.append(b.storage[:n]["observation"].clone() if n else torch.zeros(0))
            cursors.append(int(getattr(b._writer, "_cursor", n)))
        return {
            "n_stages": self.n_stages,
            "capacity": self.capacity,
            "rows": rows,
            "cursors": cursors,
            "obs_dim": self._obs_dim,
            "n_envs": self._n_envs,
            "episode_base": self._episode_base,
            "time": self._time,
            "pending": self._joined_pending(),
            "written": list(self._written),
            "demo_rows": self._demo_rows,
            "demo_end": self._demo_end,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores what :meth:`state_dict` saved (into a StageBuffers with the same ``n_stages``)."""
        if state.get("n_stages") != self.n_stages:
            raise ValueError(
                f"StageBuffers.load_state_dict: saved n_stages={state.get('n_stages')}, "
                f"this StageBuffers has n_stages={self.n_stages}."
            )
        self.capacity = int(state["capacity"])
        self._plan = None
        self._buffers = [self._make_buffer() for _ in range(self.n_stages + 1)]
        self._obs_dim = state["obs_dim"]
        for buf, rows, cursor in zip(self._buffers, state["rows"], state["cursors"], strict=True):
            if rows.shape[0]:
                buf.extend(TensorDict(observation=rows.to(self.device), batch_size=rows.shape[:1]))
                buf._writer._cursor = cursor % self.capacity
        self._sizes = [len(b) for b in self._buffers]
        # written/demo counters came with format 2 of this state (older: sizes, no demos known)
        self._written = [int(w) for w in state.get("written", self._sizes)]
        self._demo_rows, self._demo_end = (
            int(state.get("demo_rows", 0)),
            int(state.get("demo_end", 0)),
        )
        self._n_envs = state["n_envs"]
        base = state["episode_base"]
        # a CPU-side counter, whatever map_location the checkpoint was restored with
        self._episode_base = None if base is None else base.to("cpu")
        self._time = int(state["time"])
        self._pending, self._chunks = state["pending"], []
