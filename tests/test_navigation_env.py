"""Tests of the batched two-room navigation env (DrS appendix G.1)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.data import Categorical
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_drs.envs.toy.navigation import (
    ACTIONS,
    GRID_SIZE,
    MAPS,
    OBS_DIM,
    WALL_ROW,
    NavigationEnv,
    next_cell,
    observation_of,
    wall_grid,
)
from torchrl_drs.stages import StageIndicatorTransform

UP, DOWN, LEFT, RIGHT, STAY = range(5)


def _interior_cells() -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(1, 16), torch.arange(1, 16), indexing="ij")
    return torch.stack([xs, ys], -1).reshape(-1, 2)


def _oracle(agent: torch.Tensor, goal: torch.Tensor, gates: tuple[int, ...]) -> torch.Tensor:
    """A batched scripted policy: nearest gate, through it, then straight to the goal."""
    x, y = agent.unbind(-1)
    gx, gy = goal.unbind(-1)
    g = torch.tensor(gates)
    gate = g[(x.unsqueeze(-1) - g).abs().argmin(-1)]
    horiz_to = torch.where(y < WALL_ROW, gate, gx)
    action = torch.full_like(x, STAY)
    action = torch.where(y < gy, torch.full_like(x, UP), action)  # also through the gate
    action = torch.where((y > WALL_ROW) & (x == gx) & (y > gy), torch.full_like(x, DOWN), action)
    action = torch.where((y != WALL_ROW) & (x < horiz_to), torch.full_like(x, RIGHT), action)
    action = torch.where((y != WALL_ROW) & (x > horiz_to), torch.full_like(x, LEFT), action)
    return action


# ------------------------------------------------------------------- the map
def test_wall_grid_layout() -> None:
    walls = wall_grid(MAPS["A"])
    assert walls.shape == (GRID_SIZE, GRID_SIZE) and walls.dtype == torch.bool
    assert walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()
    assert torch.equal(
        (~walls[WALL_ROW]).nonzero().flatten(), torch.tensor(MAPS["A"])
    )  # [y, x] indexing
    interior_rooms = torch.cat([walls[1:WALL_ROW, 1:-1], walls[WALL_ROW + 1 : -1, 1:-1]])
    assert not interior_rooms.any()  # 2 x (7 x 15) free cells
    assert int((~walls).sum()) == 2 * 7 * 15 + 2


def test_maps_a_and_b_differ_only_in_gates() -> None:
    assert MAPS == {"A": (2, 14), "B": (6, 10)}
    a, b = NavigationEnv(2, map="A", seed=0), NavigationEnv(2, map="B", seed=0)
    diff = (a.walls ^ b.walls).nonzero().tolist()
    assert diff == [[WALL_ROW, 2], [WALL_ROW, 6], [WALL_ROW, 10], [WALL_ROW, 14]]
    assert (a.map_name, a.gates, b.map_name, b.gates) == ("A", (2, 14), "B", (6, 10))
    assert NavigationEnv(2, seed=0).gates == MAPS["A"]  # default map
    custom = NavigationEnv(2, gates=(7,), seed=0)
    assert custom.map_name is None and custom.gates == (7,)
    assert torch.equal(custom.walls, wall_grid((7,)))
    # everything but the walls is the same
    assert a.observation_spec == b.observation_spec and a.action_spec == b.action_spec


@pytest.mark.parametrize(
    "kwargs",
    [
        {"map": "C"},
        {"map": "A", "gates": (2, 14)},
        {"gates": (0, 5)},
        {"gates": (3, 3)},
        {"gates": ()},
        {"max_steps": 0},
    ],
)
def test_bad_arguments(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        NavigationEnv(2, **kwargs)


# ---------------------------------------------------------------- dynamics
def test_next_cell_walls_gates_and_stay() -> None:
    walls = wall_grid(MAPS["A"])
    cells = torch.tensor(
        [
            [5, 5],  # open: every action moves
            [5, 5],
            [5, 5],
            [5, 5],
            [5, 5],
            [2, 7],  # below gate 2: up passes
            [2, 8],  # in the gate: up enters the top room
            [2, 8],  # in the gate: left/right are walls
            [3, 7],  # below the wall: up is blocked
            [3, 9],  # above the wall: down is blocked
            [1, 1],  # corner: left and down are blocked
            [1, 1],
            [15, 15],  # corner: right and up are blocked
            [15, 15],
        ]
    )
    actions = torch.tensor(
        [UP, DOWN, LEFT, RIGHT, STAY, UP, UP, LEFT, UP, DOWN, LEFT, DOWN, RIGHT, UP]
    )
    expected = [
        [5, 6],
        [5, 4],
        [4, 5],
        [6, 5],
        [5, 5],
        [2, 8],
        [2, 9],
        [2, 8],
        [3, 7],
        [3, 9],
        [1, 1],
        [1, 1],
        [15, 15],
        [15, 15],
    ]
    assert next_cell(cells, actions, walls).tolist() == expected
    assert NavigationEnv(2, map="A", seed=0).next_cell(cells, actions).tolist() == expected
    # Map B: the cell below x = 2 is now a wall, x = 6 is a gate.
    env_b = NavigationEnv(2, map="B", seed=0)
    assert env_b.next_cell(torch.tensor([[2, 7], [6, 7]]), torch.tensor([UP, UP])).tolist() == [
        [2, 7],
        [6, 8],
    ]
    # Batched over extra dims: every cell x every action.
    grid = _interior_cells()
    grid = grid[~env_b.walls[grid[:, 1], grid[:, 0]]]  # the free cells, gates included
    nxt = env_b.next_cell(grid[:, None, :], torch.arange(5))
    assert nxt.shape == (grid.shape[0], 5, 2)
    assert torch.equal(nxt[:, STAY], grid)
    assert not env_b.walls[nxt[..., 1], nxt[..., 0]].any()  # never inside a wall


def test_step_matches_next_cell_and_observation_of() -> None:
    env = NavigationEnv(64, map="B", max_steps=30, seed=3)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(40):
        agent, goal = env.agent_xy, env.goal_xy
        assert torch.equal(td["observation"], env.observation_of(agent, goal))
        assert torch.equal(td["observation"], observation_of(agent, goal, env.walls))
        action = torch.randint(0, 5, (64,), generator=gen)
        td["action"] = action
        td = env.step(td)
        nxt = td["next"]
        new_agent = env.agent_xy
        assert torch.equal(new_agent, env.next_cell(agent, action))
        assert torch.equal(nxt["success"], (new_agent == goal).all(-1))
        td = env.maybe_reset(td.get("next").clone())  # auto-reset of the done ones


def test_oracle_reaches_goal_success_terminated_reward() -> None:
    for name in ("A", "B"):
        env = NavigationEnv(128, map=name, seed=1)
        td = env.reset()
        assert not td["success"].any()
        finished = torch.zeros(128, dtype=torch.bool)
        # oracle paths: <= 6 steps to the nearest gate, 8 up, 13 across, 6 up
        for _ in range(6 + 8 + 13 + 6):
            td["action"] = _oracle(env.agent_xy, env.goal_xy, env.gates)
            nxt = env.step(td)["next"]
            success = nxt["success"]
            assert success[finished].all()  # no auto-reset in env.step: the oracle stays
            assert torch.equal(nxt["terminated"].squeeze(-1), success)
            assert torch.equal(nxt["reward"].squeeze(-1), success.float())
            assert torch.equal(nxt["done"], nxt["terminated"] | nxt["truncated"])
            assert not nxt["truncated"].any()
            finished |= success
            if finished.all():
                break
            td = nxt.clone()
        assert finished.all(), f"map {name}: oracle failed in {int((~finished).sum())} envs"


def test_truncation_at_max_steps() -> None:
    env = NavigationEnv(8, max_steps=5, seed=0)
    td = env.reset()
    td["action"] = torch.full((8,), STAY)
    for t in range(1, 6):
        nxt = env.step(td)["next"]
        assert (env.elapsed_steps == t).all()
        assert not nxt["terminated"].any() and not nxt["success"].any()
        assert (nxt["truncated"].all() and nxt["done"].all()) == (t == 5)
        assert nxt["truncated"].any() == (t == 5)
        assert torch.equal(nxt["reward"], torch.zeros(8, 1))
        td = nxt.clone().set("action", td["action"])
    assert NavigationEnv(1, seed=0).max_steps == 100


def test_success_on_last_step_is_terminated_not_truncated() -> None:
    # The oracle's episodes are >= 2 steps; with max_steps = exact path length the
    # final step is a success, which is reported as terminated only.
    env = NavigationEnv(256, max_steps=100, seed=5)
    td = env.reset()
    done_at = torch.full((256,), -1)
    for t in range(1, 50):
        td["action"] = _oracle(env.agent_xy, env.goal_xy, env.gates)
        nxt = env.step(td)["next"]
        new = nxt["success"] & (done_at < 0)
        done_at[new] = t
        if (done_at > 0).all():
            break
        td = nxt.clone()
    lengths = done_at
    env = NavigationEnv(256, max_steps=int(lengths.min()), seed=5)
    td = env.reset()
    for _ in range(int(lengths.min())):
        td["action"] = _oracle(env.agent_xy, env.goal_xy, env.gates)
        nxt = env.step(td)["next"]
        td = nxt.clone()
    hit = lengths == lengths.min()
    assert torch.equal(nxt["terminated"].squeeze(-1), hit)
    assert torch.equal(nxt["truncated"].squeeze(-1), ~hit)
    assert nxt["done"].all()


# ------------------------------------------------------------------ resets
def test_partial_reset_mask() -> None:
    env = NavigationEnv(6, seed=0)
    td = env.reset()
    td["action"] = torch.tensor([UP, RIGHT, LEFT, UP, STAY, DOWN])
    env.step(td)
    env.step(td)
    agent, goal = env.agent_xy, env.goal_xy
    for mask in (
        torch.tensor([True, False, True, False, False, True]),
        torch.tensor([[False], [True], [False], [False], [True], [False]]),
    ):
        before_t = env.elapsed_steps
        agent, goal = env.agent_xy, env.goal_xy
        # as env.rollout does: the current root data plus the mask
        root = TensorDict(observation=env.observation_of(agent, goal), batch_size=[6])
        out = env.reset(root.set("_reset", mask))
        m = mask.reshape(6)
        assert torch.equal(env.agent_xy[~m], agent[~m])
        assert torch.equal(env.goal_xy[~m], goal[~m])
        assert torch.equal(env.elapsed_steps, torch.where(m, 0, before_t))
        assert torch.equal(out["observation"], env.observation_of(env.agent_xy, env.goal_xy))
        assert out["success"].shape == (6,) and not out["success"].any()
    # resampled envs get new cells (with these seeds, at least one differs)
    env2 = NavigationEnv(256, seed=0)
    a0, g0 = env2.agent_xy, env2.goal_xy
    env2.reset(TensorDict({"_reset": torch.ones(256, dtype=torch.bool)}, batch_size=[256]))
    assert (env2.agent_xy != a0).any(-1).float().mean() > 0.9
    assert (env2.goal_xy != g0).any(-1).float().mean() > 0.9


def test_rollout_auto_resets() -> None:
    env = NavigationEnv(16, max_steps=5, seed=2)

    def stay(td: TensorDict) -> TensorDict:
        return td.set("action", torch.full((16,), STAY))

    ro = env.rollout(17, stay, break_when_any_done=False)
    assert ro.shape == (16, 17)
    done = ro["next", "done"].squeeze(-1)
    assert torch.equal(done, (torch.arange(1, 18) % 5 == 0).expand(16, 17))
    obs, next_obs = ro["observation"], ro["next", "observation"]
    # within an episode, the root observation is the previous "next" one
    cont = ~done[:, :-1]
    assert torch.equal(obs[:, 1:][cont], next_obs[:, :-1][cont])
    # staying: the observation is constant within an episode, new after a reset
    assert torch.equal(next_obs[:, 4], obs[:, 0])
    starts = obs[:, [0, 5, 10, 15]]
    assert (starts[:, 1:] != starts[:, :-1]).any(-1).float().mean() > 0.9
    # every reset start is in the bottom room, every goal in the top room
    y_agent, y_goal = starts[..., 1] * 16, starts[..., 3] * 16
    assert ((y_agent >= 1) & (y_agent < WALL_ROW)).all()
    assert ((y_goal > WALL_ROW) & (y_goal <= 15)).all()

    # random play over resets with the torchrl default (random) policy
    ro = NavigationEnv(32, seed=0).rollout(250, break_when_any_done=False)
    assert ro.shape == (32, 250)
    assert ro["next", "truncated"].any() and ro["next", "done"].any()
    assert not ro["success"].any()  # never at a root (reset or mid-episode) state


def test_start_and_goal_distribution() -> None:
    env = NavigationEnv(1024, seed=0)
    mask = TensorDict({"_reset": torch.ones(1024, dtype=torch.bool)}, batch_size=[1024])
    agents, goals = [], []
    for _ in range(20):
        td = env.reset(mask.clone())
        assert not td["success"].any()
        agents.append(env.agent_xy)
        goals.append(env.goal_xy)
    agents, goals = torch.cat(agents), torch.cat(goals)
    for xy, (lo, hi) in ((agents, (1, WALL_ROW - 1)), (goals, (WALL_ROW + 1, 15))):
        assert ((xy[:, 0] >= 1) & (xy[:, 0] <= 15)).all()
        assert ((xy[:, 1] >= lo) & (xy[:, 1] <= hi)).all()
        counts = torch.bincount((xy[:, 1] - lo) * 15 + xy[:, 0] - 1, minlength=105)
        assert counts.shape == (105,) and (counts > 0).all()  # every free cell of the room
        expected = xy.shape[0] / 105  # ~195 per cell
        chi2 = float(((counts - expected) ** 2 / expected).sum())
        assert chi2 < 200, chi2  # 104 dof: mean 104, sd ~14.4


def test_seed_reproducibility() -> None:
    def run(env: NavigationEnv) -> TensorDict:
        gen = torch.Generator().manual_seed(123)

        def policy(td: TensorDict) -> TensorDict:
            return td.set("action", torch.randint(0, 5, (8,), generator=gen))

        return env.rollout(150, policy, break_when_any_done=False)

    a, b = run(NavigationEnv(8, seed=7)), run(NavigationEnv(8, seed=7))
    assert torch.equal(a["observation"], b["observation"])
    assert torch.equal(a["next", "done"], b["next", "done"])
    c = run(NavigationEnv(8, seed=8))
    assert not torch.equal(a["observation"], c["observation"])
    env = NavigationEnv(8, seed=8)
    env.set_seed(7)
    assert torch.equal(run(env)["observation"], a["observation"])


# ---------------------------------------------------------------- observation
def test_observation_layout() -> None:
    env = NavigationEnv(4, map="A", seed=0)
    cells = _interior_cells()
    goal = torch.tensor([9, 13])
    obs = env.observation_of(cells, goal)
    assert obs.shape == (225, OBS_DIM) and obs.dtype == torch.float32
    assert torch.equal(obs[:, :2], cells.float() / 16)
    assert torch.equal(obs[:, 2:4], (goal.float() / 16).expand(225, 2))
    for (x, y), o in zip(cells.tolist(), obs, strict=True):
        patch = env.walls[y - 1 : y + 2, x - 1 : x + 2].flatten().float()
        assert torch.equal(o[4:], patch), (x, y)
    assert ((obs >= 0) & (obs <= 1)).all()
    # broadcasting over goals too: [cells, goals, 13]
    goals = torch.tensor([[1, 9], [15, 15]])
    assert env.observation_of(cells[:, None], goals[None]).shape == (225, 2, OBS_DIM)
    # the border cells (walls) also have a well-defined patch (outside = wall)
    corner = env.observation_of(torch.tensor([0, 0]), goal)
    assert corner[4:].tolist() == [1.0] * 8 + [0.0]  # only (1, 1) is free


def test_observation_reveals_gates_only_through_the_patch() -> None:
    env_a, env_b = NavigationEnv(2, map="A", seed=0), NavigationEnv(2, map="B", seed=0)
    cells = _interior_cells()
    goal = torch.tensor([4, 11])
    obs_a, obs_b = env_a.observation_of(cells, goal), env_b.observation_of(cells, goal)
    assert torch.equal(obs_a[:, :4], obs_b[:, :4])
    differs = (obs_a != obs_b).any(-1)
    gates = torch.tensor(MAPS["A"] + MAPS["B"])
    near_gate = ((cells[:, None, 0] - gates).abs() <= 1).any(-1) & (
        (cells[:, 1] - WALL_ROW).abs() <= 1
    )
    assert torch.equal(differs, near_gate)


# ----------------------------------------------------------------- torchrl glue
@pytest.mark.parametrize("num_envs,map_name", [(1, "A"), (5, "B")])
def test_check_env_specs(num_envs: int, map_name: str) -> None:
    env = NavigationEnv(num_envs, map=map_name, seed=0)
    check_env_specs(env)
    assert isinstance(env.action_spec, Categorical) and env.action_spec.n == len(ACTIONS) == 5
    assert env.action_spec.shape == (num_envs,) and env.action_spec.dtype == torch.int64
    assert env.observation_spec["observation"].shape == (num_envs, OBS_DIM)
    assert env.observation_spec["success"].shape == (num_envs,)
    assert env.full_reward_spec["reward"].shape == (num_envs, 1)
    assert set(env.done_keys) == {"done", "terminated", "truncated"}
    td = env.reset()
    assert all(v.device == torch.device("cpu") for v in td.values(True, True))
    assert env.walls.device == torch.device("cpu")


def test_device_argument() -> None:
    device = "cuda" if torch.cuda.is_available() else "cpu"
    env = NavigationEnv(8, device=device, seed=0)
    td = env.rollout(10, break_when_any_done=False)
    assert td.device == torch.device(device)
    assert all(v.device.type == torch.device(device).type for v in td.values(True, True))
    assert env.walls.device.type == torch.device(device).type


def test_stage_indicator_transform_one_stage() -> None:
    env = TransformedEnv(NavigationEnv(8, max_steps=40, seed=0), StageIndicatorTransform({}))
    check_env_specs(env)
    base = env.base_env

    def oracle(td: TensorDict) -> TensorDict:
        return td.set("action", _oracle(base.agent_xy, base.goal_xy, base.gates))

    ro = env.rollout(40, oracle, break_when_any_done=False)
    assert ro["observation"].shape[-1] == OBS_DIM  # K = 1: no indicator appended
    stage = ro["next", "stage"].squeeze(-1)
    assert torch.equal(stage.bool(), ro["next", "success"])
    assert ro["next", "success"].any(-1).all()


def test_dqn_smoke() -> None:
    torch.manual_seed(0)
    env = NavigationEnv(16, seed=0)
    actor = QValueActor(
        MLP(in_features=OBS_DIM, out_features=5, num_cells=[32]),
        in_keys=["observation"],
        spec=env.action_spec_unbatched,  # per-sample spec: works for any batch shape
    )
    assert actor.action_space == "categorical"
    explore = EGreedyModule(env.action_spec_unbatched, eps_init=0.5, annealing_num_steps=10)
    policy = TensorDictSequential(actor, explore)
    with torch.no_grad():
        ro = env.rollout(20, policy, break_when_any_done=False)
    assert ro["action"].shape == (16, 20) and ro["action"].dtype == torch.int64
    assert ro["action_value"].shape == (16, 20, 5)
    loss = DQNLoss(actor, delay_value=True, loss_function="l2")
    assert loss.action_space == "categorical"
    loss.make_value_estimator(gamma=0.99)
    updater = SoftUpdate(loss, tau=0.005)
    opt = torch.optim.Adam(loss.parameters(), lr=1e-3)
    before = [p.detach().clone() for p in actor.parameters()]
    out = loss(ro.reshape(-1))
    assert out["loss"].ndim == 0 and torch.isfinite(out["loss"])
    out["loss"].backward()
    opt.step()
    updater.step()
    explore.step(ro.numel())
    assert any(not torch.equal(a, b) for a, b in zip(before, actor.parameters(), strict=True))
