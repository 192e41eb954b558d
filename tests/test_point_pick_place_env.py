"""Tests of the batched 2D point pick-and-place env (three stages: grasped, placed, success)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module
from hydra.utils import instantiate
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_drs.buffers import StageBuffers
from torchrl_drs.envs.toy.point_pick_place import (
    FAMILY,
    OBS_DIM,
    OBS_LAYOUT,
    PLACE_THRESHOLD,
    STEP_SIZE,
    VARIANTS,
    PointPickPlaceEnv,
    make_demos,
    scripted_action,
)
from torchrl_drs.stages import StageIndicatorTransform

REPO = Path(__file__).resolve().parents[1]
INDICATORS = dict(FAMILY.indicators)


def _act(n: int, dx: float = 0.0, dy: float = 0.0, grip: float = -1.0) -> torch.Tensor:
    return torch.tensor([[dx, dy, grip]]).expand(n, 3).clone()


def _staged(env: PointPickPlaceEnv) -> TransformedEnv:
    return TransformedEnv(env, StageIndicatorTransform(INDICATORS))


def _scripted_policy(td: TensorDictBase) -> TensorDictBase:
    return td.set("action", scripted_action(td["observation"]))


def _random_policy(gen: torch.Generator):
    def policy(td: TensorDictBase) -> TensorDictBase:
        n = td.batch_size[0]
        return td.set("action", torch.rand(n, 3, generator=gen) * 2 - 1)

    return policy


# ----------------------------------------------------------------- dynamics
def test_move_and_clamp_to_arena() -> None:
    env = PointPickPlaceEnv(2, seed=0)
    td = env.reset()
    env.set_state(
        gripper_xy=torch.tensor([[0.0, 0.0], [0.98, -0.99]]),
        object_xy=torch.tensor([0.5, 0.5]),
    )
    td["action"] = torch.tensor([[1.0, -0.5, -1.0], [1.0, -1.0, -1.0]])
    out = env.step(td)["next"]
    torch.testing.assert_close(env.gripper_xy, torch.tensor([[0.05, -0.025], [1.0, -1.0]]))
    vel = out["observation"][:, OBS_LAYOUT["velocity"]]
    torch.testing.assert_close(vel, torch.tensor([[1.0, -0.5], [0.4, -0.2]]))
    # actions beyond the spec are clipped to [-1, 1]
    td["action"] = torch.tensor([[5.0, 0.0, -1.0], [-5.0, 0.0, -1.0]])
    env.step(td)
    torch.testing.assert_close(env.gripper_xy[:, 0], torch.tensor([0.1, 0.95]))


@pytest.mark.parametrize("variant", ["train", "test"])
def test_grasp_within_radius_only(variant: str) -> None:
    r = VARIANTS[variant]["grasp_radius"]
    dists = torch.tensor([0.0, 0.5 * r, 0.98 * r, 1.02 * r, 2 * r, 0.5])
    env = PointPickPlaceEnv(len(dists), variant=variant, seed=0)
    td = env.reset()
    env.set_state(
        gripper_xy=torch.zeros(2),
        object_xy=torch.stack([dists, torch.zeros_like(dists)], -1),
    )
    td["action"] = _act(len(dists), grip=1.0)
    out = env.step(td)["next"]
    expected = dists <= r
    assert torch.equal(out["is_grasped"], expected)
    assert torch.equal(out["observation"][:, 9].bool(), expected)
    assert out["observation"][:, 8].bool().all()  # all closed
    # a grasped object is pulled to the gripper centre
    g2o = out["observation"][:, OBS_LAYOUT["gripper_to_obj"]]
    assert torch.equal(g2o[expected], torch.zeros(int(expected.sum()), 2))


def test_grasp_needs_a_closing_step() -> None:
    env = PointPickPlaceEnv(1, seed=0)
    td = env.reset()
    env.set_state(gripper_xy=torch.tensor([0.0, 0.0]), object_xy=torch.tensor([0.1, 0.0]))
    # close away from the object, then move onto it while closed: no grasp
    td["action"] = _act(1, grip=1.0)
    td = env.step(td)["next"]
    td["action"] = _act(1, dx=1.0, grip=1.0)
    td = env.step(td)["next"]
    td = env.step(td.set("action", _act(1, dx=1.0, grip=1.0)))["next"]
    torch.testing.assert_close(env.gripper_xy, torch.tensor([[0.1, 0.0]]))
    assert not td["is_grasped"].any()
    # open, then close again: grasped
    td = env.step(td.set("action", _act(1, grip=-1.0)))["next"]
    assert not td["is_grasped"].any()
    td = env.step(td.set("action", _act(1, grip=1.0)))["next"]
    assert td["is_grasped"].all()


def test_carried_object_follows_then_release_leaves_it() -> None:
    env = PointPickPlaceEnv(1, variant="train", seed=0)
    td = env.reset()
    env.set_state(
        gripper_xy=torch.tensor([0.0, 0.0]),
        object_xy=torch.tensor([0.02, 0.0]),
        goal_xy=torch.tensor([-0.8, -0.8]),
    )
    td = env.step(td.set("action", _act(1, grip=1.0)))["next"]
    assert td["is_grasped"].all()
    for _ in range(4):
        td = env.step(td.set("action", _act(1, dx=1.0, dy=0.5, grip=1.0)))["next"]
        torch.testing.assert_close(env.object_xy, env.gripper_xy)
    torch.testing.assert_close(env.object_xy, torch.tensor([[0.2, 0.1]]))
    # opening releases: the object stays, the gripper moves on
    td = env.step(td.set("action", _act(1, dx=-1.0, grip=-1.0)))["next"]
    assert not td["is_grasped"].any() and td["observation"][0, 8] == 0.0
    torch.testing.assert_close(env.object_xy, torch.tensor([[0.2, 0.1]]))
    torch.testing.assert_close(env.gripper_xy, torch.tensor([[0.15, 0.1]]))
    torch.testing.assert_close(
        td["observation"][:, OBS_LAYOUT["obj_to_goal"]], torch.tensor([[-1.0, -0.9]])
    )


def test_mass_slows_carrying_and_inertia_keeps_velocity() -> None:
    heavy = PointPickPlaceEnv(1, object_mass=2.0, seed=0)
    td = heavy.reset()
    heavy.set_state(gripper_xy=torch.zeros(2), object_xy=torch.zeros(2), grasped=torch.tensor(True))
    td = heavy.step(td.set("action", _act(1, dx=1.0, grip=1.0)))["next"]
    torch.testing.assert_close(heavy.gripper_xy, torch.tensor([[STEP_SIZE / 2, 0.0]]))
    heavy.set_state(grasped=torch.tensor(False))
    heavy.step(td.set("action", _act(1, dx=1.0)))  # not carrying: full speed
    torch.testing.assert_close(heavy.gripper_xy, torch.tensor([[1.5 * STEP_SIZE, 0.0]]))

    drift = PointPickPlaceEnv(1, inertia=0.5, seed=0)
    td = drift.reset()
    drift.set_state(gripper_xy=torch.zeros(2), object_xy=torch.tensor([0.9, 0.9]))
    td = drift.step(td.set("action", _act(1, dx=1.0)))["next"]  # v = 0.5 * 0.05
    td = drift.step(td.set("action", _act(1, dx=0.0)))["next"]  # v = 0.5 * v
    torch.testing.assert_close(drift.gripper_xy[0, 0], torch.tensor(0.025 + 0.0125))
    torch.testing.assert_close(td["observation"][0, 6], torch.tensor(0.25))


def test_success_needs_placed_and_still() -> None:
    env = PointPickPlaceEnv(3, seed=0)
    td = env.reset()
    goal = torch.tensor([0.5, 0.5])
    env.set_state(
        gripper_xy=torch.tensor([[0.5, 0.5], [0.5, 0.5], [0.5 + 2 * PLACE_THRESHOLD, 0.5]]),
        goal_xy=goal,
        grasped=torch.tensor(True),
    )
    td["action"] = torch.tensor([[0.1, 0.0, 1.0], [0.5, 0.0, 1.0], [0.0, 0.0, 1.0]])
    out = env.step(td)["next"]
    assert out["is_placed"].tolist() == [True, True, False]
    assert out["success"].tolist() == [True, False, False]  # speed 0.005 vs 0.025 per step
    assert out["terminated"].squeeze(-1).tolist() == [True, False, False]
    assert out["reward"].squeeze(-1).tolist() == [1.0, 0.0, 0.0]
    assert not out["truncated"].any()


def test_truncation_at_max_steps() -> None:
    env = PointPickPlaceEnv(4, max_steps=5, seed=0)
    roll = env.rollout(5, lambda td: td.set("action", _act(4)))
    assert roll["next", "truncated"][:, -1].all() and not roll["next", "truncated"][:, :-1].any()
    assert not roll["next", "terminated"].any()


# ------------------------------------------------------------ stages, resets
def test_scripted_episode_indicators_and_stage_order() -> None:
    env = _staged(PointPickPlaceEnv(8, variant="train", seed=1))
    roll = env.rollout(100, _scripted_policy, break_when_any_done=False)
    done = roll["next", "done"].squeeze(-1)
    first = done.to(torch.uint8).argmax(1)  # end of each env's first episode
    assert torch.equal(roll["stage"][:, 0].squeeze(-1), torch.zeros(8, dtype=torch.long))
    n_solved = 0
    for i in range(8):
        end = int(first[i])
        stage = roll["next", "stage"][i, : end + 1].squeeze(-1)
        assert (stage.diff() >= 0).all()  # the scripted policy never regresses
        if roll["next", "success"][i, end]:
            n_solved += 1
            assert stage.unique_consecutive().tolist() == [0, 1, 2, 3]
            g = int(roll["next", "is_grasped"][i].nonzero()[0])
            p = int(roll["next", "is_placed"][i].nonzero()[0])
            assert g < p <= end
            assert not roll["next", "success"][i, :end].any()
            assert roll["next", "terminated"][i, end] and not roll["next", "truncated"][i, end]
    assert n_solved >= 7
    obs = roll["next", "observation"]
    assert obs.shape[-1] == OBS_DIM + 2
    torch.testing.assert_close(obs[..., -2], roll["next", "is_grasped"].float())
    torch.testing.assert_close(obs[..., OBS_DIM - 1], roll["next", "is_grasped"].float())


def test_rollout_auto_resets() -> None:
    env = PointPickPlaceEnv(6, seed=0)
    roll = env.rollout(150, _scripted_policy, break_when_any_done=False)
    assert roll.shape == (6, 150)
    done = roll["next", "done"].squeeze(-1)
    assert int(done.sum()) >= 6  # every env finished at least one episode
    nxt = roll["observation"][:, 1:][done[:, :-1]]  # first obs after a done = a reset obs
    assert nxt.shape[0] > 0
    assert (nxt[:, 6:10] == 0).all()  # still, open, not grasped
    assert (torch.linalg.vector_norm(nxt[:, 4:6], dim=-1) >= 0.3).all()


def test_partial_reset_mask() -> None:
    env = PointPickPlaceEnv(4, seed=0)
    td = env.reset()
    for _ in range(3):
        td = env.step(td.set("action", _act(4, dx=0.3, dy=0.3, grip=1.0)))["next"]
    before = (env.gripper_xy, env.object_xy, env.goal_xy)
    mask = torch.tensor([True, False, True, False])
    out = env.reset(td.set("_reset", mask.unsqueeze(-1)))
    assert env.elapsed_steps.tolist() == [0, 3, 0, 3]
    after = (env.gripper_xy, env.object_xy, env.goal_xy)
    for b, a in zip(before, after, strict=True):
        assert torch.equal(a[~mask], b[~mask])
        assert (a[mask] != b[mask]).any(-1).all()
    assert (out["observation"][mask, 6:8] == 0).all()
    assert not out["done"].any()


@pytest.mark.parametrize("variant", ["train", "test"])
@pytest.mark.parametrize("num_envs", [1, 5])
@pytest.mark.parametrize("reward_mode", ["sparse", "dense"])
def test_check_env_specs(variant: str, num_envs: int, reward_mode: str) -> None:
    env = PointPickPlaceEnv(num_envs, variant=variant, reward_mode=reward_mode, seed=0)
    check_env_specs(env)
    check_env_specs(_staged(env))
    roll = env.rollout(100, _scripted_policy, break_when_any_done=False)
    box = env.observation_spec["observation"].space
    obs = roll["next", "observation"]  # [N, T, D] vs the [N, D] box
    assert (obs >= box.low.unsqueeze(1)).all() and (obs <= box.high.unsqueeze(1)).all()
    assert _staged(env).observation_spec["observation"].shape[-1] == OBS_DIM + 2


def test_seed_reproducibility() -> None:
    def run(seed: int) -> TensorDictBase:
        env = PointPickPlaceEnv(8, seed=seed)
        return env.rollout(
            120, _random_policy(torch.Generator().manual_seed(5)), break_when_any_done=False
        )

    a, b, c = run(3), run(3), run(4)
    assert torch.equal(a["next", "observation"], b["next", "observation"])
    assert torch.equal(a["observation"], b["observation"])
    assert not torch.equal(a["observation"][:, 0], c["observation"][:, 0])
    env = PointPickPlaceEnv(8, seed=3)
    env.set_seed(3)
    torch.testing.assert_close(env.reset()["observation"], a["observation"][:, 0])


def test_variants_differ_only_in_documented_parameters() -> None:
    assert set(VARIANTS) == {"train", "test"}
    assert (
        set(VARIANTS["train"])
        == set(VARIANTS["test"])
        == {
            "grasp_radius",
            "object_mass",
            "inertia",
        }
    )
    assert VARIANTS["train"]["grasp_radius"] == 0.06 and VARIANTS["test"]["grasp_radius"] == 0.04
    tr, te = PointPickPlaceEnv(16, variant="train", seed=7), PointPickPlaceEnv(16, "test", seed=7)
    assert (tr.variant, te.variant) == ("train", "test")
    assert PointPickPlaceEnv(2, seed=0).variant == "train"  # the default
    assert PointPickPlaceEnv(2, grasp_radius=0.05, seed=0).variant is None
    same = ("step_size", "place_threshold", "still_speed", "max_steps")
    assert all(getattr(tr, k) == getattr(te, k) for k in same)
    assert tr.observation_spec == te.observation_spec and tr.action_spec == te.action_spec
    # the same seed gives the same starts: positions do not depend on the variant
    assert torch.equal(tr.reset()["observation"], te.reset()["observation"])
    assert torch.equal(tr.goal_xy, te.goal_xy)


def test_start_distribution() -> None:
    env = PointPickPlaceEnv(4000, variant="test", seed=0)
    env.reset()
    g, o, goal = env.gripper_xy, env.object_xy, env.goal_xy
    for xy in (g, o, goal):
        assert xy.abs().max() <= 1.0
        assert xy.min() < -0.95 and xy.max() > 0.95  # the whole arena is used
        assert xy.mean(0).abs().max() < 0.05
    assert (torch.linalg.vector_norm(goal - o, dim=-1) >= 0.3).all()
    assert (torch.linalg.vector_norm(g - o, dim=-1) >= 0.1).all()


# ------------------------------------------------------------ rates, demos
@pytest.mark.parametrize("variant", ["train", "test"])
def test_random_play_never_succeeds(variant: str) -> None:
    env = _staged(PointPickPlaceEnv(3000, variant=variant, seed=0))
    roll = env.rollout(100, _random_policy(torch.Generator().manual_seed(0)))
    assert roll.shape == (3000, 100)  # no episode ended early
    assert not roll["next", "success"].any()
    assert roll["next", "is_grasped"].any(1).float().mean() < 0.06
    assert roll["next", "is_placed"].any(1).float().mean() < 0.002


@pytest.mark.parametrize("variant", ["train", "test"])
def test_scripted_policy_solves_both_variants(variant: str) -> None:
    env = PointPickPlaceEnv(1000, variant=variant, seed=2)
    roll = env.rollout(100, _scripted_policy, break_when_any_done=False)
    done = roll["next", "done"].squeeze(-1)
    first = done.to(torch.uint8).argmax(1)
    solved = roll["next", "success"].gather(1, first.unsqueeze(1))
    assert solved.float().mean() >= 0.98


def test_make_demos_returns_successful_episodes() -> None:
    demos = make_demos(10, variant="train", seed=0)
    obs = demos["next", "observation"]
    assert obs.ndim == 2 and obs.shape[-1] == OBS_DIM + 2
    assert demos["episode"].unique().tolist() == list(range(10))
    for i in range(10):
        ep = demos[demos["episode"] == i]
        success = ep["next", "success"]
        assert success[-1] and not success[:-1].any()  # ends at its (single) success
        assert ep["next", "done"][:-1].sum() == 0
        assert ep["next", "stage"][-1].item() == 3
        assert ep["stage"][0].item() == 0  # starts at a reset
    buffers = StageBuffers(n_stages=3)
    assert buffers.add_demos(demos) == obs.shape[0]
    assert buffers.sizes[-1] == obs.shape[0]
    assert make_demos(3, variant="test", seed=1)["next", "observation"].shape[-1] == OBS_DIM + 2


def test_dense_reward_increases_along_scripted_episode() -> None:
    env = PointPickPlaceEnv(64, reward_mode="dense", seed=0)
    roll = env.rollout(100, _scripted_policy, break_when_any_done=False)
    r = roll["next", "reward"].squeeze(-1)
    assert (r >= 0).all() and (r <= 1).all()
    success = roll["next", "success"]
    assert torch.equal(r[success], torch.ones(int(success.sum())))
    assert (r[~success] <= 0.8).all()
    done = roll["next", "done"].squeeze(-1)
    first = done.to(torch.uint8).argmax(1)
    gains, ups = [], []
    for i in range(64):
        ep = r[i, : first[i] + 1]
        gains.append(ep[-1] - ep[0])
        ups.append((ep.diff() > 0).float().mean())
    assert (torch.stack(gains) > 0).all()
    assert torch.stack(ups).mean() > 0.6  # rises on most steps
    # dense and normalized_dense are the same reward
    env2 = PointPickPlaceEnv(64, reward_mode="normalized_dense", seed=0)
    roll2 = env2.rollout(100, _scripted_policy, break_when_any_done=False)
    assert torch.equal(roll2["next", "reward"], roll["next", "reward"])


# ------------------------------------------------------------- construction
@pytest.mark.parametrize(
    "kwargs",
    [
        {"variant": "B"},
        {"reward_mode": "shaped"},
        {"num_envs": 0},
        {"max_steps": 0},
        {"grasp_radius": 0.0},
        {"object_mass": 0.5},
        {"inertia": 1.0},
        {"step_size": -0.1},
    ],
)
def test_bad_arguments(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        PointPickPlaceEnv(**{"num_envs": 2, **kwargs})


def test_device_argument_and_scripted_action_checks() -> None:
    env = PointPickPlaceEnv(2, device="cpu", seed=0)
    td = env.reset()
    assert td.device == torch.device("cpu") and td["observation"].dtype == torch.float32
    with pytest.raises(ValueError, match="columns"):
        scripted_action(torch.zeros(2, OBS_DIM - 1))
    assert scripted_action(torch.zeros(5, OBS_DIM + 2)).shape == (5, 3)


@pytest.mark.parametrize("variant", ["train", "test"])
def test_task_configs_instantiate_like_the_trainer(variant: str) -> None:
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose("learn", overrides=[f"task=point_pick_place_{variant}"]).task
    assert cfg.family == "point_pick_place" and cfg.horizon == 100
    assert dict(cfg.indicators) == INDICATORS and cfg.success_key == "success"
    env = instantiate(cfg.env, num_envs=3, seed=0, reward_mode="normalized_dense", device="cpu")
    assert isinstance(env, PointPickPlaceEnv) and env.variant == variant
    assert env.params == VARIANTS[variant] and env.max_steps == cfg.horizon
