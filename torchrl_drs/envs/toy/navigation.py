"""Two-room grid navigation (DrS paper, appendix G.1) as a batched, pure-torch TorchRL env.

The world is a ``17 x 17`` grid (:data:`GRID_SIZE`) whose border cells are walls,
leaving a ``15 x 15`` interior. A horizontal wall on row :data:`WALL_ROW` (``y = 8``)
splits the interior into a bottom room (rows ``1..7``) and a top room (rows
``9..15``), joined by two one-cell gates in that wall. The agent starts in the
bottom room and must reach a goal cell in the top room. The gates are the only
thing that distinguishes the training map ``"A"`` (gates at ``x = 2`` and ``14``)
from the test map ``"B"`` (``x = 6`` and ``10``), see :data:`MAPS`: a policy that
memorised where the gates of A are fails on B, while a reward that learned
"get through the wall" transfers.

Conventions used throughout this module:

- A cell is an ``(x, y)`` pair of ``int64`` (``x`` = column, ``y`` = row, ``y``
  grows *upwards*: the top room has the larger ``y``). Wall grids are indexed
  ``walls[y, x]``.
- Actions are integers ``0..4`` = ``up`` (``y + 1``), ``down`` (``y - 1``),
  ``left`` (``x - 1``), ``right`` (``x + 1``), ``stay`` (:data:`ACTIONS`). A move
  into a wall leaves the agent where it is.
- The observation has 13 values: agent ``x, y``, goal ``x, y`` divided by
  ``GRID_SIZE - 1 = 16`` (so in ``[0, 1]``), then the ``3 x 3`` patch of walls around
  the agent, ``1.0`` = wall, in row-major order over ``[y, x]`` with increasing
  ``y`` and ``x``: ``patch[3 * (dy + 1) + (dx + 1)] = walls[y + dy, x + dx]``, i.e.
  ``walls[y - 1 : y + 2, x - 1 : x + 2].flatten()``. The gate positions are not
  observed (only through the patch when the agent stands next to a gate).

Everything is a tensor of shape ``[num_envs, ...]`` on the env's device; one
step is a handful of vectorised torch ops, with no Python loop over envs.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from torchrl_drs.envs.family import TaskFamily, register_family
from torchrl_drs.envs.toy._torch_env import BatchedTorchEnv

__all__ = [
    "FAMILY",
    "ACTIONS",
    "GRID_SIZE",
    "MAPS",
    "OBS_DIM",
    "WALL_ROW",
    "NavigationEnv",
    "next_cell",
    "observation_of",
    "wall_grid",
]

#: Side of the square grid, border walls included.
GRID_SIZE: int = 17
#: Row (``y``) of the wall between the bottom room (``y < 8``) and the top room (``y > 8``).
WALL_ROW: int = 8
#: Gate ``x`` positions of the named maps: ``"A"`` for learning, ``"B"`` for reuse.
MAPS: dict[str, tuple[int, int]] = {"A": (2, 14), "B": (6, 10)}
#: Action names, in index order.
ACTIONS: tuple[str, ...] = ("up", "down", "left", "right", "stay")
#: Size of the observation vector.
OBS_DIM: int = 13

# (dx, dy) of each action, in ACTIONS order.
_DELTAS = ((0, 1), (0, -1), (-1, 0), (1, 0), (0, 0))
# Scale of the xy part of the observation.
_XY_SCALE = float(GRID_SIZE - 1)
# The padded wall grid has one extra ring of walls so that the patch of any
# in-grid cell (border cells included) stays in bounds.
_PAD = GRID_SIZE + 2


def _check_gates(gates: Sequence[int]) -> tuple[int, ...]:
    gates = tuple(int(g) for g in gates)
    if len(gates) == 0 or len(set(gates)) != len(gates):
        raise ValueError(f"gates must be distinct x positions, got {gates}.")
    for g in gates:
        if not 1 <= g <= GRID_SIZE - 2:
            raise ValueError(
                f"gate x = {g} is not an interior column (1..{GRID_SIZE - 2}); gates={gates}."
            )
    return gates


def wall_grid(gates: Sequence[int], device: torch.device | str | None = None) -> torch.Tensor:
    """Returns the wall map of a navigation grid with the given gates.

    Args:
        gates (sequence of int): ``x`` positions of the gates in the wall row
            (:data:`WALL_ROW`), each in ``1..15`` (for instance ``MAPS["A"]``).
        device (torch.device, optional): device of the result. Defaults to the CPU.

    Returns:
        A bool tensor of shape ``[17, 17]``, indexed ``[y, x]``, ``True`` = wall.

    Examples:
        >>> walls = wall_grid(MAPS["A"])
        >>> walls.shape, walls.dtype
        (torch.Size([17, 17]), torch.bool)
        >>> walls[8].nonzero().flatten().tolist() == [x for x in range(17) if x not in (2, 14)]
        True
        >>> bool(walls[0, 5]), bool(walls[3, 5]), bool(walls[8, 2])  # border, room, gate
        (True, False, False)
    """
    gates = _check_gates(gates)
    walls = torch.zeros(GRID_SIZE, GRID_SIZE, dtype=torch.bool, device=device)
    walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
    walls[WALL_ROW, :] = True
    walls[WALL_ROW, list(gates)] = False
    return walls


def _pad_walls(walls: torch.Tensor) -> torch.Tensor:
    """The flattened ``[19 * 19]`` wall grid with an extra ring of walls."""
    padded = torch.ones(_PAD, _PAD, dtype=torch.bool, device=walls.device)
    padded[1:-1, 1:-1] = walls
    return padded.flatten()


def _flat_index(xy: torch.Tensor) -> torch.Tensor:
    """Index of cell ``xy`` in the flattened padded grid."""
    return (xy[..., 1] + 1) * _PAD + (xy[..., 0] + 1)


def _cell_of(flat: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`_flat_index`: the ``(x, y)`` cells ``[..., 2]`` of flat indices."""
    return torch.stack([flat % _PAD - 1, flat // _PAD - 1], -1)


def _check_cells(xy: torch.Tensor, name: str) -> None:
    if xy.shape[-1:] != (2,) or xy.dtype.is_floating_point or xy.dtype == torch.bool:
        raise ValueError(
            f"{name} must be an integer tensor of (x, y) cells with shape [..., 2]; got "
            f"dtype={xy.dtype}, shape={tuple(xy.shape)}."
        )


_PATCH_OFFSETS = tuple(dy * _PAD + dx for dy in (-1, 0, 1) for dx in (-1, 0, 1))


def observation_of(
    agent_xy: torch.Tensor, goal_xy: torch.Tensor, walls: torch.Tensor
) -> torch.Tensor:
    """Builds navigation observations for arbitrary (agent, goal) cells, without stepping.

    Args:
        agent_xy (torch.Tensor): integer cells ``(x, y)`` of the agent, shape ``[..., 2]``,
            each coordinate in ``0..16`` (cells outside the grid read as walls in the patch).
        goal_xy (torch.Tensor): integer cells of the goal, broadcastable with ``agent_xy``.
        walls (torch.Tensor): the bool ``[17, 17]`` wall grid (:func:`wall_grid`).

    Returns:
        A float32 tensor of shape ``[..., 13]`` (layout in the module docstring), on
        ``walls.device``.

    Examples:
        >>> import torch
        >>> walls = wall_grid(MAPS["A"])
        >>> obs = observation_of(torch.tensor([2, 7]), torch.tensor([8, 12]), walls)
        >>> obs[:4] * 16
        tensor([ 2.,  7.,  8., 12.])
        >>> obs[4:].view(3, 3)  # rows y = 6, 7, 8; the gate is above the agent
        tensor([[0., 0., 0.],
                [0., 0., 0.],
                [1., 0., 1.]])
    """
    _check_cells(agent_xy, "agent_xy")
    _check_cells(goal_xy, "goal_xy")
    device = walls.device
    agent_xy = agent_xy.to(device=device, dtype=torch.long)
    goal_xy = goal_xy.to(device=device, dtype=torch.long)
    agent_xy, goal_xy = torch.broadcast_tensors(agent_xy, goal_xy)
    flat = _pad_walls(walls).to(torch.float32)
    offsets = torch.tensor(_PATCH_OFFSETS, device=device)
    return _observation(agent_xy, goal_xy, flat, offsets)


def _observation(
    agent_xy: torch.Tensor, goal_xy: torch.Tensor, flat_walls: torch.Tensor, offsets: torch.Tensor
) -> torch.Tensor:
    patch = flat_walls[_flat_index(agent_xy).unsqueeze(-1) + offsets]
    xy = torch.cat([agent_xy, goal_xy], -1).to(torch.float32).div_(_XY_SCALE)
    return torch.cat([xy, patch], -1)


def next_cell(agent_xy: torch.Tensor, action: torch.Tensor, walls: torch.Tensor) -> torch.Tensor:
    """The deterministic dynamics: the cell reached from ``agent_xy`` by ``action``.

    Args:
        agent_xy (torch.Tensor): integer cells ``(x, y)``, shape ``[..., 2]``, inside the grid.
        action (torch.Tensor): integer actions in ``0..4`` (:data:`ACTIONS`), shape ``[...]``
            broadcastable with ``agent_xy[..., 0]``.
        walls (torch.Tensor): the bool ``[17, 17]`` wall grid (:func:`wall_grid`).

    Returns:
        The next cells, int64 of shape ``[..., 2]``: the target cell, or ``agent_xy`` if
        the target is a wall.

    Examples:
        >>> import torch
        >>> walls = wall_grid(MAPS["A"])
        >>> cells = torch.tensor([[2, 7], [3, 7], [1, 1], [5, 5]])
        >>> next_cell(cells, torch.tensor([0, 0, 2, 4]), walls).tolist()  # gate, wall, wall, stay
        [[2, 8], [3, 7], [1, 1], [5, 5]]
    """
    _check_cells(agent_xy, "agent_xy")
    device = walls.device
    deltas = torch.tensor(_DELTAS, device=device)
    flat = _pad_walls(walls)
    return _next_cell(agent_xy.to(device=device, dtype=torch.long), action.to(device), flat, deltas)


def _next_cell(
    agent_xy: torch.Tensor, action: torch.Tensor, flat_walls: torch.Tensor, deltas: torch.Tensor
) -> torch.Tensor:
    cand = agent_xy + deltas[action.long()]
    blocked = flat_walls[_flat_index(cand)].unsqueeze(-1)
    return torch.where(blocked, agent_xy, cand)


class NavigationEnv(BatchedTorchEnv):
    """Batched two-room grid navigation (DrS appendix G.1), in pure torch.

    ``num_envs`` independent episodes are stepped at once. At reset the agent is
    put uniformly at random on a free cell of the bottom room (rows ``1..7``) and
    the goal on a free cell of the top room (rows ``9..15``). An episode ends with
    ``terminated`` (and ``success``) when the agent steps onto the goal, or with
    ``truncated`` after ``max_steps`` steps. The reward is sparse: ``1.0`` on the
    success step, ``0.0`` otherwise (learned rewards replace it downstream).

    Grid, action and observation conventions are given in the module docstring
    (:mod:`torchrl_drs.envs.toy.navigation`).

    Keys and specs (``B = (num_envs,)``):

    - ``"observation"``: float32 ``[*B, 13]``, :class:`~torchrl.data.Bounded` in ``[0, 1]``.
    - ``"success"``: bool ``[*B]`` (no trailing 1, as
      :class:`~torchrl_drs.stages.StageIndicatorTransform` reads it), at every step and
      at reset (always ``False`` at reset: the start and goal rooms differ).
    - ``"action"``: :class:`~torchrl.data.Categorical` with 5 values, int64 ``[*B]``
      (an integer index, not one-hot). It works with
      :class:`~torchrl.modules.QValueActor` (which infers
      ``action_space="categorical"`` from the spec),
      :class:`~torchrl.modules.EGreedyModule` and :class:`~torchrl.objectives.DQNLoss`
      (built from that actor, or with ``action_space="categorical"``). Give those
      modules the per-sample spec ``env.action_spec_unbatched`` (shape ``[]``):
      ``QValueActor`` reads a plain spec's shape as the shape of *one* action, so
      ``env.action_spec`` (shape ``[num_envs]``) makes it raise a shape error.
    - ``"reward"``: float32 ``[*B, 1]`` = ``success``.
    - ``"terminated"`` = success, ``"truncated"`` = time limit reached without
      success, ``"done"`` = either; bool ``[*B, 1]``.

    Partial resets follow the torchrl protocol: an ``"_reset"`` mask (``[*B]`` or
    ``[*B, 1]``) in the tensordict passed to :meth:`reset` resamples the start, the
    goal and the step counter of the masked envs only, which is what
    :meth:`~torchrl.envs.EnvBase.rollout`, ``step_and_maybe_reset`` and the
    collectors do for envs that are done.

    Args:
        num_envs (int): number of parallel episodes. Defaults to ``16``.
        map (str, optional): ``"A"`` (training, gates at ``x = 2, 14``) or ``"B"``
            (test, gates at ``x = 6, 10``); see :data:`MAPS`. Defaults to ``"A"``
            unless ``gates`` is given.
        max_steps (int): time limit in steps. Defaults to ``100``, the limit of the
            independent prototype (docs/findings.md §1): the longest
            shortest path from a start to a goal is 28 steps on both maps,
            so 100 leaves room to explore while random play still succeeds in
            1-2% of episodes.
        device (torch.device, optional): device of every tensor. Defaults to the CPU.
        seed (int, optional): seed of the env's private :class:`torch.Generator`
            (also settable with :meth:`set_seed`). If ``None``, it is drawn from
            torch's global generator.
        gates (sequence of int, optional): explicit gate ``x`` positions, instead of
            ``map``. Exactly one of ``map`` and ``gates`` may be given.
        reward_mode (str): only ``"sparse"`` (reward = success); accepted so that the
            recipes build every task the same way.

    Attributes:
        gates (tuple[int, ...]): the gate ``x`` positions.
        map_name (str or None): the name of the map if it is one of :data:`MAPS`.
        walls (torch.Tensor): the bool ``[17, 17]`` wall grid, indexed ``[y, x]``.

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = NavigationEnv(num_envs=4, map="B", seed=0)
        >>> check_env_specs(env)
        >>> td = env.reset()
        >>> td["observation"].shape, td["success"].shape
        (torch.Size([4, 13]), torch.Size([4]))
        >>> td["action"] = torch.full((4,), ACTIONS.index("up"))
        >>> out = env.step(td)["next"]
        >>> out["reward"].shape, out["done"].shape
        (torch.Size([4, 1]), torch.Size([4, 1]))
        >>> rollout = env.rollout(250, break_when_any_done=False)  # auto-resets
        >>> rollout.shape
        torch.Size([4, 250])
        >>> env.observation_of(torch.tensor([6, 7]), torch.tensor([1, 9]))[4:].view(3, 3)[2]
        tensor([1., 0., 1.])

        A DQN actor takes the per-sample action spec:

        >>> from torchrl.modules import MLP, QValueActor
        >>> actor = QValueActor(
        ...     MLP(in_features=13, out_features=5, num_cells=[32]),
        ...     in_keys=["observation"],
        ...     spec=env.action_spec_unbatched,
        ... )
        >>> actor(env.reset())["action"].shape
        torch.Size([4])
    """

    def __init__(
        self,
        num_envs: int = 16,
        map: str | None = None,
        max_steps: int = 100,
        device: torch.device | str | None = None,
        seed: int | None = None,
        gates: Sequence[int] | None = None,
        reward_mode: str = "sparse",
    ) -> None:
        if reward_mode != "sparse":
            raise ValueError(
                f"NavigationEnv: reward_mode must be 'sparse' (the domain has no engineered "
                f"dense reward), got {reward_mode!r}."
            )
        if map is not None and gates is not None:
            raise ValueError("NavigationEnv: pass either `map` or `gates`, not both.")
        if gates is None:
            map = "A" if map is None else map
            if map not in MAPS:
                raise ValueError(f"NavigationEnv: unknown map {map!r}; known maps: {sorted(MAPS)}.")
            gates = MAPS[map]
        gates = _check_gates(gates)
        if num_envs < 1:
            raise ValueError(f"NavigationEnv: num_envs must be >= 1, got {num_envs}.")
        if max_steps < 1:
            raise ValueError(f"NavigationEnv: max_steps must be >= 1, got {max_steps}.")
        device = torch.device("cpu" if device is None else device)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs = num_envs
        self.max_steps = int(max_steps)
        self.gates: tuple[int, ...] = gates
        self.map_name: str | None = next((k for k, v in MAPS.items() if v == gates), None)

        self.walls = wall_grid(gates, device=device)
        # Internally a cell is its index in the flattened grid padded with one ring of
        # walls (see _flat_index); a step is then a few gathers on these tables.
        self._flat_walls = _pad_walls(self.walls)
        self._flat_deltas = torch.tensor([dy * _PAD + dx for dx, dy in _DELTAS], device=device)
        ys, xs = torch.meshgrid(
            torch.arange(GRID_SIZE, device=device),
            torch.arange(GRID_SIZE, device=device),
            indexing="ij",
        )
        cells = torch.stack([xs, ys], -1).reshape(-1, 2)  # every in-grid (x, y)
        flat = _flat_index(cells)
        # observation = _agent_obs[agent] + _goal_obs[goal] (exactly observation_of).
        self._agent_obs = torch.zeros(_PAD * _PAD, OBS_DIM, device=device)
        self._agent_obs[flat] = observation_of(cells, torch.zeros_like(cells), self.walls)
        self._goal_obs = torch.zeros(_PAD * _PAD, OBS_DIM, device=device)
        self._goal_obs[flat, 2:4] = cells.to(torch.float32) / _XY_SCALE
        free = ~self.walls[cells[:, 1], cells[:, 0]]
        self._bottom_cells = flat[free & (cells[:, 1] < WALL_ROW)]
        self._top_cells = flat[free & (cells[:, 1] > WALL_ROW)]

        b = (num_envs,)
        self.observation_spec = Composite(
            observation=Bounded(0.0, 1.0, shape=(*b, OBS_DIM), dtype=torch.float32, device=device),
            success=Categorical(2, shape=b, dtype=torch.bool, device=device),
            shape=b,
            device=device,
        )
        self.action_spec = Categorical(len(ACTIONS), shape=b, dtype=torch.int64, device=device)
        self.reward_spec = Unbounded(shape=(*b, 1), dtype=torch.float32, device=device)
        self._init_batched(num_envs, device, seed)
        # A valid placeholder state until the first reset, drawn without the generator so
        # that ``set_seed(s)`` then ``reset()`` replays ``NavigationEnv(seed=s).reset()``.
        self._agent = self._bottom_cells[:1].repeat(num_envs)  # flat cells
        self._goal = self._top_cells[:1].repeat(num_envs)
        self._t = torch.zeros(num_envs, dtype=torch.long, device=device)

    # ----------------------------------------------------------------- helpers
    @property
    def agent_xy(self) -> torch.Tensor:
        """The agent cells ``(x, y)`` of every env, int64 ``[num_envs, 2]`` (a copy)."""
        return _cell_of(self._agent)

    @property
    def goal_xy(self) -> torch.Tensor:
        """The goal cells ``(x, y)`` of every env, int64 ``[num_envs, 2]`` (a copy)."""
        return _cell_of(self._goal)

    @property
    def elapsed_steps(self) -> torch.Tensor:
        """Steps taken in the current episode of every env, int64 ``[num_envs]`` (a copy)."""
        return self._t.clone()

    def observation_of(self, agent_xy: torch.Tensor, goal_xy: torch.Tensor) -> torch.Tensor:
        """Observations ``[..., 13]`` of arbitrary (agent, goal) cells on this env's map.

        See :func:`observation_of`; ``agent_xy`` and ``goal_xy`` are integer
        ``[..., 2]`` cells ``(x, y)``, broadcastable. Used, for instance, to draw a
        learned reward over every cell and action.

        Examples:
            >>> import torch
            >>> env = NavigationEnv(2, map="A", seed=0)
            >>> ys, xs = torch.meshgrid(torch.arange(1, 16), torch.arange(1, 16), indexing="ij")
            >>> cells = torch.stack([xs, ys], -1)  # [15, 15, 2], cells[y - 1, x - 1] = (x, y)
            >>> env.observation_of(cells, torch.tensor([8, 12])).shape
            torch.Size([15, 15, 13])
        """
        _check_cells(agent_xy, "agent_xy")
        _check_cells(goal_xy, "goal_xy")
        agent_xy = agent_xy.to(device=self.device, dtype=torch.long)
        goal_xy = goal_xy.to(device=self.device, dtype=torch.long)
        agent_xy, goal_xy = torch.broadcast_tensors(agent_xy, goal_xy)
        return self._agent_obs[_flat_index(agent_xy)] + self._goal_obs[_flat_index(goal_xy)]

    def next_cell(self, agent_xy: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The cells ``[..., 2]`` reached from ``agent_xy`` by ``action`` on this env's map.

        See :func:`next_cell`.

        Examples:
            >>> import torch
            >>> env = NavigationEnv(2, map="B", seed=0)
            >>> env.next_cell(torch.tensor([[6, 7], [2, 7]]), torch.tensor([0, 0])).tolist()
            [[6, 8], [2, 7]]
        """
        _check_cells(agent_xy, "agent_xy")
        agent_xy = agent_xy.to(device=self.device, dtype=torch.long)
        return _cell_of(self._move(_flat_index(agent_xy), action.to(self.device).long()))

    # -------------------------------------------------------------- EnvBase API
    def _sample(self, cells: torch.Tensor) -> torch.Tensor:
        idx = torch.randint(
            0, cells.shape[0], (self.num_envs,), generator=self._gen, device=self.device
        )
        return cells[idx]

    def _resample(self, mask: torch.Tensor | None) -> None:
        # Always draws for every env (fixed RNG use per reset call, no host sync), then
        # keeps the draws of the masked envs only.
        agent = self._sample(self._bottom_cells)
        goal = self._sample(self._top_cells)
        if mask is None:
            self._agent.copy_(agent)
            self._goal.copy_(goal)
            self._t.zero_()
        else:
            torch.where(mask, agent, self._agent, out=self._agent)
            torch.where(mask, goal, self._goal, out=self._goal)
            self._t.masked_fill_(mask, 0)

    def _move(self, flat: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        cand = flat + self._flat_deltas[action]
        return torch.where(self._flat_walls[cand], flat, cand)

    def _output(self) -> dict[str, torch.Tensor]:
        return {
            "observation": self._agent_obs[self._agent] + self._goal_obs[self._goal],
            "success": self._agent == self._goal,
        }

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if action.shape != self.batch_size:
            action = action.reshape(self.batch_size)
        # In-place state updates (no nn.Module.__setattr__ on the hot path); the outputs
        # below are fresh tensors, never views of the state.
        agent, t = self._agent, self._t
        cand = agent + self._flat_deltas[action]
        torch.where(self._flat_walls[cand], agent, cand, out=agent)
        t.add_(1)
        success = agent == self._goal
        terminated = success.unsqueeze(-1).clone()  # no aliasing between output keys
        truncated = (t >= self.max_steps).unsqueeze_(-1).logical_and_(~terminated)
        out = {
            "observation": self._agent_obs[agent] + self._goal_obs[self._goal],
            "success": success,
            "reward": terminated.to(torch.float32),
            "terminated": terminated,
            "truncated": truncated,
            "done": terminated | truncated,
        }
        return TensorDict(out, batch_size=self.batch_size, device=self.device)


#: The family, declared once (see :class:`~torchrl_drs.envs.family.TaskFamily`): one
#: stage (success only); learn on map A, reuse on map B.
FAMILY = register_family(
    TaskFamily(
        name="navigation",
        indicators={},
        success_key="success",
        horizon=100,
        env_target="torchrl_drs.envs.toy.navigation.NavigationEnv",
        split_option="map",
        splits={"train": "A", "test": "B"},
        description="17x17 two-room grid, gates moved between maps A and B (pure torch, DQN)",
    )
)
