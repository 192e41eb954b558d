"""The HalfCheetah family (appendix G.2) on real MuJoCo, against Gymnasium's own HalfCheetah-v5."""

from __future__ import annotations

import contextlib
import csv
import io
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type

from torchrl_drs.agents import load_agent
from torchrl_drs.buffers import StageBuffers
from torchrl_drs.envs import get_family
from torchrl_drs.envs.locomotion.halfcheetah import (
    FRONT_LEG_JOINTS,
    OBS_DIM,
    SUCCESS_RETURN,
    HalfCheetahEnv,
    _base_model,
    make_demos,
)
from torchrl_drs.stages import StageIndicatorTransform
from torchrl_drs.trainer import make_env, train

MAX_STEPS = 7  # a short time limit: the checks cross several resets


@pytest.fixture
def gym_env(tmp_path, monkeypatch):
    """``gym.make("HalfCheetah-v5", max_episode_steps=...)``, the reference.

    Compiling its model makes MuJoCo write a deprecation warning to
    ``MUJOCO_LOG.TXT`` in the working directory: a temporary one here.
    """
    monkeypatch.chdir(tmp_path)
    made = []

    def make(max_steps: int = 1000) -> gym.Env:
        with contextlib.redirect_stderr(io.StringIO()):
            made.append(gym.make("HalfCheetah-v5", max_episode_steps=max_steps))
        return made[-1]

    yield make
    for env in made:
        env.close()


def _walk(env: HalfCheetahEnv, steps: int, seed: int = 0):
    """``steps`` torchrl steps with random actions; the stepped data and the state after each."""
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    starts = [(env.qpos, env.qvel)]  # the full state (x included) each root observation came from
    rows = []
    for _ in range(steps):
        td["action"] = torch.rand(env.num_envs, 6, generator=gen) * 2 - 1
        data, td = env.step_and_maybe_reset(td)
        rows.append(data)
        starts.append((env.qpos, env.qvel))
    return torch.stack(rows, 1), starts


# ----------------------------------------------------------------- the env
@pytest.mark.parametrize("variant", ["train", "test"])
@pytest.mark.parametrize("reward_mode", ["sparse", "dense"])
def test_specs_and_rollout(variant: str, reward_mode: str) -> None:
    env = HalfCheetahEnv(2, variant=variant, max_steps=MAX_STEPS, seed=0, reward_mode=reward_mode)
    check_env_specs(env)
    data = env.rollout(2 * MAX_STEPS, break_when_any_done=False)
    assert data["next", "observation"].shape == (2, 2 * MAX_STEPS, OBS_DIM)
    assert data["next", "observation"].dtype == torch.float32
    for key in ("success", "episode_return"):
        assert data["next", key].shape == (2, 2 * MAX_STEPS)
    for key in ("done", "terminated", "truncated", "reward"):
        assert data["next", key].shape == (2, 2 * MAX_STEPS, 1)
    done = data["next", "done"].squeeze(-1)
    assert done.sum(1).tolist() == [2, 2]  # the time limit, twice
    assert done[:, MAX_STEPS - 1].all() and done[:, -1].all()


def test_trajectories_match_gymnasium_bit_for_bit_across_time_limit_resets(gym_env) -> None:
    """Observation, reward and truncation of every step, and the reset states, as gym.make's."""
    env = HalfCheetahEnv(2, max_steps=MAX_STEPS, seed=3, reward_mode="dense")
    steps = 2 * MAX_STEPS + 3
    data, starts = _walk(env, steps)
    ref = gym_env(MAX_STEPS)
    for i in range(2):
        t = 0
        while t < steps:
            ref.reset(seed=0)
            qpos, qvel = starts[t]
            ref.unwrapped.set_state(qpos[i], qvel[i])  # the reset state this episode began in
            root = np.concatenate([qpos[i, 1:], qvel[i]]).astype(np.float32)
            assert torch.equal(data[i, t]["observation"], torch.from_numpy(root))
            assert float(data[i, t]["episode_return"]) == 0.0 and int(env.max_steps) == MAX_STEPS
            if t:  # after a done: the root is the reset state, the done step's next the final one
                final = data[i, t - 1]["next", "observation"]
                assert bool(data[i, t - 1]["next", "done"]) and not torch.equal(
                    final, data[i, t]["observation"]
                )
            ret = 0.0
            while t < steps:
                obs, reward, terminated, truncated, _ = ref.step(data[i, t]["action"].numpy())
                ret += reward
                step = data[i, t]["next"]
                assert torch.equal(step["observation"], torch.from_numpy(obs.astype(np.float32)))
                assert float(step["reward"]) == np.float32(reward), (i, t)
                assert float(step["episode_return"]) == pytest.approx(ret, rel=1e-6, abs=1e-5)
                assert bool(step["truncated"]) == truncated and not terminated
                t += 1
                if truncated:
                    break


def test_resets_are_gymnasiums_start_distribution(gym_env) -> None:
    env = HalfCheetahEnv(512, seed=0)
    env.reset()
    ref = gym_env().unwrapped
    dq = env.qpos - ref.init_qpos
    assert np.abs(dq).max() <= 0.1 and np.abs(dq).max() > 0.09  # U(-0.1, 0.1) per joint
    assert 0.09 < env.qvel.std() < 0.11 and abs(env.qvel.mean()) < 0.01  # 0.1 * N(0, 1)
    again = HalfCheetahEnv(512, seed=0)
    again.reset()
    assert np.array_equal(again.qpos, env.qpos)  # seeded


def test_partial_reset_resets_only_the_masked_envs() -> None:
    env = HalfCheetahEnv(3, seed=0)
    td = env.reset()
    td["action"] = torch.ones(3, 6)
    td = env.step(td)["next"]
    before = env.qpos
    td["_reset"] = torch.tensor([[False], [True], [False]])
    out = env.reset(td)
    after = env.qpos
    assert np.array_equal(after[[0, 2]], before[[0, 2]]) and not np.array_equal(after[1], before[1])
    assert env.elapsed_steps.tolist() == [1, 0, 1]
    assert out["episode_return"][1] == 0 and out["episode_return"][0] != 0


def test_model_is_gymnasiums_without_writing_a_mujoco_log(gym_env, tmp_path) -> None:
    ref = gym_env().unwrapped.model  # compiled with the file's deprecated settotalmass
    assert (tmp_path / "MUJOCO_LOG.TXT").is_file()
    (tmp_path / "MUJOCO_LOG.TXT").unlink()
    _base_model.cache_clear()  # compile ours here, after the reference
    ours = HalfCheetahEnv(1).mj_model
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    fields = [name for name in dir(ref) if isinstance(getattr(ref, name), np.ndarray)]
    assert len(fields) > 100
    for name in fields:  # every array of the compiled model, masses and constants included
        assert np.array_equal(getattr(ours, name), getattr(ref, name)), name


def test_damping_variant_scales_exactly_the_front_leg_joints(gym_env) -> None:
    ref = gym_env().unwrapped.model
    train_env, test_env = HalfCheetahEnv(1, variant="train"), HalfCheetahEnv(1, variant="test")
    front = {int(ref.jnt_dofadr[ref.joint(j).id]) for j in FRONT_LEG_JOINTS}
    assert len(front) == 3
    assert np.array_equal(train_env.mj_model.dof_damping, ref.dof_damping)
    for dof in range(ref.nv):
        want = ref.dof_damping[dof] * (1.5 if dof in front else 1.0)
        assert test_env.mj_model.dof_damping[dof] == want, dof
    assert [test_env.damping(j) for j in FRONT_LEG_JOINTS] == [6.75, 4.5, 2.25]  # 4.5, 3, 1.5
    for field in ("body_mass", "jnt_stiffness", "actuator_gear", "dof_armature", "geom_friction"):
        assert np.array_equal(getattr(test_env.mj_model, field), getattr(ref, field)), field
    # the variants start alike and part under the same actions
    a = HalfCheetahEnv(1, variant="train", seed=0)
    b = HalfCheetahEnv(1, variant="test", seed=0)
    ta, tb = a.reset(), b.reset()
    assert torch.equal(ta["observation"], tb["observation"])
    ta["action"] = tb["action"] = torch.ones(1, 6)
    assert not torch.equal(a.step(ta)["next", "observation"], b.step(tb)["next", "observation"])


# ----------------------------------------------------------------- success
def test_success_is_known_at_the_episodes_end_and_routes_whole_episodes() -> None:
    """An episode succeeds iff its return (the env's own reward) exceeds the threshold."""
    spec = gym.spec("HalfCheetah-v5")
    assert SUCCESS_RETURN == spec.reward_threshold == 4800.0
    assert get_family("halfcheetah").horizon == spec.max_episode_steps == 1000
    assert HalfCheetahEnv(1).success_return == 4800.0

    def episode(threshold: float, reward_mode: str = "sparse"):
        env = HalfCheetahEnv(
            2, max_steps=MAX_STEPS, success_return=threshold, seed=5, reward_mode=reward_mode
        )
        return _walk(env, MAX_STEPS, seed=1)[0]

    dense = episode(float("inf"), "dense")
    returns = dense["next", "episode_return"][:, -1]
    assert torch.allclose(returns, dense["next", "reward"].sum((1, 2)), atol=1e-4)
    assert returns[0] != returns[1]
    # a threshold between the two episodes' returns: exactly the better one succeeds
    data = episode(float(returns.mean()))
    win = int(returns.argmax())
    success = data["next", "success"]
    assert success[win].tolist() == [False] * (MAX_STEPS - 1) + [True]
    assert not success[1 - win].any()
    last = data[:, -1]["next"]
    assert last["terminated"].squeeze(-1).tolist() == [i == win for i in range(2)]
    assert last["truncated"].squeeze(-1).tolist() == [i != win for i in range(2)]
    assert data["next", "reward"].sum().item() == 1.0 and data["next", "reward"][win, -1] == 1
    # one-stage stage buffers: the successful episode whole in B_1, the other whole in B_0
    staged = StageIndicatorTransform({})(data.get("next").clone())
    staged = staged.select("observation", "stage", "done")
    buffers = StageBuffers(1)
    assert sorted(buffers.extend(data.empty().set("next", staged)).tolist()) == [0, 1]
    assert buffers.sizes == [MAX_STEPS, MAX_STEPS]


# ----------------------------------------------------------------- trainer
def _compose(task: str, *overrides: str, config: str = "learn"):
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return compose(config, overrides=[f"task={task}", *overrides])


def test_task_configs_build_the_family_env() -> None:
    for task, damping in (("halfcheetah_train", 4.5), ("halfcheetah_test", 6.75)):
        cfg = _compose(task, "reward=dense")
        assert cfg.task.horizon == 1000 and dict(cfg.task.indicators) == {}
        env = make_env(cfg, num_envs=2, seed=0)
        assert env.base_env.damping("fthigh") == damping and env.base_env.reward_mode != "sparse"
        td = env.rand_step(env.reset())
        assert td["next", "observation"].shape == (2, OBS_DIM)  # one stage: nothing appended
        assert td["next", "stage"].tolist() == [[0], [0]]


def test_evaluation_reports_the_human_return_whatever_reward_trains_the_agent() -> None:
    """eval/env_return is the env's own return; under reward=dense it equals eval/return."""
    from torchrl.data import Bounded

    from torchrl_drs.agents import SACAgent
    from torchrl_drs.metrics import evaluate

    torch.manual_seed(0)
    policy = SACAgent(OBS_DIM, Bounded(-1.0, 1.0, shape=(6,)), hidden=8, depth=1).policy
    out = {}
    for reward in ("dense", "sparse"):
        cfg = _compose("halfcheetah_test", f"reward={reward}", "task.env.max_steps=30")
        out[reward] = evaluate(make_env(cfg, num_envs=2, seed=3), policy, 4, 30, ["success"])
    assert out["dense"]["eval/env_return"] == pytest.approx(out["dense"]["eval/return"], abs=1e-3)
    assert out["dense"]["eval/return"] != 0.0
    # same episodes (same seeds, deterministic policy) under the sparse reward
    assert out["sparse"]["eval/env_return"] == pytest.approx(out["dense"]["eval/env_return"])
    assert out["sparse"]["eval/return"] == 0.0


TINY = [
    "algo=sac_cpu",
    "algo.agent.hidden=16",
    "algo.collector.num_envs=4",
    "algo.collector.train_every=32",
    "algo.collector.learning_starts=64",
    "algo.replay.batch_size=32",
    "task.env.max_steps=20",
    # random 20-step episodes have returns around -5: about half the agent's episodes
    # succeed at this bar, so both stage buffers fill in a tiny run
    "+task.env.success_return=-5.0",
    "total_steps=320",
    "log_every=160",
    "eval.every=0",
    "eval.episodes=2",
    "checkpoint.every=100000",
    "progress=false",
]
DISC = ["reward.disc.batch_size=32", "reward.disc.min_episodes=4"]


def test_the_human_reward_policy_gives_demos_for_drs_learning_then_reuse(tmp_path: Path) -> None:
    """The whole chain: SAC on the env's own reward, its policy's demos, DrS learn, DrS reuse."""
    dense_dir, learn_dir, reuse_dir = tmp_path / "dense", tmp_path / "learn", tmp_path / "reuse"
    train(_compose("halfcheetah_train", "reward=dense", *TINY, config="reuse"), dense_dir)
    policy = load_agent(dense_dir)[0].policy
    td = HalfCheetahEnv(3, seed=0).reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a, b = policy(td.clone())["action"], policy(td.clone())["action"]
    assert a.shape == (3, 6) and torch.equal(a, b) and a.abs().max() <= 1
    # the tiny policy runs nowhere: a bar every episode clears, to test the plumbing
    demos = make_demos(policy, 3, num_envs=4, max_steps=20, success_return=-1e9)
    assert demos["episode"].unique().tolist() == [0, 1, 2] and demos.shape == (60,)
    assert demos["next", "success"].sum() == 3 and demos["next", "stage"].max() == 1
    demo_file = tmp_path / "demos.pt"
    torch.save(demos.to_dict(), demo_file)
    # the same through the family (what drs-demos halfcheetah --agent <run> does)
    from torchrl_drs.envs import get_family

    get_family("halfcheetah").make_demos(
        3, tmp_path / "agent.pt", agent=dense_dir, verbose=False, max_steps=20, success_return=-1e9
    )
    again = torch.load(tmp_path / "agent.pt", weights_only=True)
    assert torch.equal(again["next"]["observation"], demos["next", "observation"])

    train(
        _compose("halfcheetah_train", "reward=drs", f"demos={demo_file}", *TINY, *DISC), learn_dir
    )
    rows = list(csv.DictReader((learn_dir / "metrics.csv").open()))
    assert any(r.get("disc/accuracy_head0") for r in rows)  # the head trained
    assert any(float(r.get("disc/buffer0") or 0) > 0 for r in rows)
    assert all(float(r["disc/buffer1"]) >= 60 for r in rows if r.get("disc/buffer1"))
    reward = learn_dir / "reward.pt"
    assert reward.is_file()
    final = train(
        _compose(
            "halfcheetah_test",
            "reward=drs",
            f"reward.checkpoint={reward}",
            *TINY,
            *DISC,
            config="reuse",
        ),
        reuse_dir,
    )
    assert final["step"] == 320.0 and "eval/success_rate" in final
    # the human return is logged beside the learned reward's, in training and evaluation
    assert "eval/env_return" in final and "train/env_return" in final
    sampled = [
        r["train/sampled_reward"] for r in csv.DictReader((reuse_dir / "metrics.csv").open())
    ]
    values = [float(v) for v in sampled if v]
    assert values and all(-2.34 < v <= -1.0 for v in values)  # the DrS band of K = 1
