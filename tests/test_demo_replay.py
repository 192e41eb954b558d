"""algo.demo_ratio: demo transitions in the agent's batches (RLPD-style), through the real trainer."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module
from tensordict import TensorDict
from tiny_point import TINY
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import TransformedEnv

from torchrl_drs import StageDiscriminator, StageRewardTransform
from torchrl_drs.agents import SACAgent
from torchrl_drs.builders import make_demo_sampling, make_reward_transform
from torchrl_drs.config import ConfigError, validate_config
from torchrl_drs.demo_replay import (
    DemoMixedReplay,
    demo_batch_size,
    demo_transitions,
    make_demo_replay,
)
from torchrl_drs.envs.toy.point_pick_place import PointPickPlaceEnv, make_demos
from torchrl_drs.replay import replay_keys
from torchrl_drs.reward import stage_reward
from torchrl_drs.stages import StageIndicatorTransform
from torchrl_drs.trainer import train

INDICATORS = {"grasped": "is_grasped", "placed": "is_placed"}


def _env(n: int = 4) -> TransformedEnv:
    return TransformedEnv(
        PointPickPlaceEnv(num_envs=n, seed=0), StageIndicatorTransform(INDICATORS)
    )


def _agent_and_rb(env, batch_size: int = 6):
    agent = SACAgent(12, env.action_spec_unbatched, hidden=8, depth=1)
    rb = ReplayBuffer(storage=LazyTensorStorage(1000), batch_size=batch_size)
    rb.append_transform(StageRewardTransform(StageDiscriminator(12, 3)))
    return agent, rb


def _cfg(phase: str, *overrides: str):
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return compose(phase, overrides=[*TINY, *overrides])


def test_demo_batch_size():
    assert [demo_batch_size(256, r) for r in (0.0, 0.25, 0.5, 0.999)] == [0, 64, 128, 255]
    assert demo_batch_size(10, 0.001) == 1  # a positive ratio always draws a demo row


def test_point_demos_become_transitions_with_the_collectors_layout():
    env = _env()
    agent, rb = _agent_and_rb(env)
    keys = replay_keys(agent.loss, rb)
    rows = demo_transitions(make_demos(3), env, keys)
    # what store_batch keeps of a real collector batch of this env
    collected = env.rollout(5, break_when_any_done=False).reshape(-1).select(*keys, strict=False)
    got = {k: (v.shape[1:], v.dtype) for k, v in rows.items(include_nested=True, leaves_only=True)}
    want = {
        k: (v.shape[1:], v.dtype) for k, v in collected.items(include_nested=True, leaves_only=True)
    }
    assert got == want
    demos = make_demos(3)
    assert torch.equal(rows["next", "observation"], demos["next", "observation"])
    assert torch.equal(rows["next", "done"], demos["next", "done"])


def test_maniskill_layout_gets_done_terminated_from_success_and_episode_ends():
    # load_maniskill_demos's layout: no done / terminated / truncated / reward entries
    env = _env()
    stage = torch.tensor([[0], [1], [3], [0], [1]])
    success = torch.tensor([[False], [False], [True], [False], [False]])
    demos = TensorDict(
        observation=torch.randn(5, 12),
        action=torch.rand(5, 3) * 2 - 1,
        stage=stage,
        episode=torch.tensor([0, 0, 0, 1, 1]),
        next=TensorDict(
            observation=torch.randn(5, 12), stage=stage, success=success, batch_size=[5]
        ),
        batch_size=[5],
    )
    keys = [("next", "done"), ("next", "terminated"), ("next", "truncated"), ("next", "reward")]
    rows = demo_transitions(demos, env, keys)
    assert rows["next", "terminated"].view(-1).tolist() == [False, False, True, False, False]
    assert rows["next", "truncated"].view(-1).tolist() == [False, False, False, False, True]
    assert rows["next", "done"].view(-1).tolist() == [False, False, True, False, True]
    assert rows["next", "reward"].abs().sum() == 0  # replaced at sample time


def test_demos_without_actions_are_refused_with_the_fix():
    env = _env()
    agent, rb = _agent_and_rb(env)
    demos = make_demos(2).exclude("action")  # the reference .pkl files hold observations only
    with pytest.raises(ValueError, match=r"no entry action.*algo\.demo_ratio=0"):
        demo_transitions(demos, env, replay_keys(agent.loss, rb))


def test_demos_of_another_layout_or_action_range_are_refused():
    env = _env()
    agent, rb = _agent_and_rb(env)
    keys = replay_keys(agent.loss, rb)
    demos = make_demos(2)
    wide = demos.clone()
    wide["observation"] = torch.zeros(demos.shape[0], 13)
    with pytest.raises(ValueError, match=r"observation has shape \(13,\).*\(12,\)"):
        demo_transitions(wide, env, keys)
    far = demos.clone()
    far["action"] = far["action"] * 0 + 3.0
    with pytest.raises(ValueError, match=r"outside the env's action bounds \[-1, 1\]"):
        demo_transitions(far, env, keys)


def test_mixed_batch_holds_the_demo_share_with_the_current_learned_reward():
    env = _env()
    agent, rb = _agent_and_rb(env, batch_size=6)
    disc = rb.transform[0].discriminator
    disc.mark_trained(torch.ones(3, dtype=torch.bool))
    online = env.rollout(20, break_when_any_done=False).reshape(-1)
    rb.extend(online.select(*replay_keys(agent.loss, rb), strict=False))
    demos = make_demos(4)
    mixed = make_demo_replay(
        demos, env, rb, replay_keys(agent.loss, rb), StageRewardTransform(disc), batch_size=2
    )
    batch = mixed.sample()
    assert batch.shape == (8,) and len(mixed) == len(rb) == online.shape[0]
    demo_obs = demos["next", "observation"]
    tail = batch["next", "observation"][-2:]
    assert all((demo_obs == row).all(-1).any() for row in tail)  # the last 2 rows are demo rows
    expected = stage_reward(disc, batch["next", "observation"], batch["next", "stage"], "drs")
    torch.testing.assert_close(batch["next", "reward"], expected.reshape(-1, 1))
    with torch.no_grad():  # a discriminator update changes the demo rows' reward too
        disc.b2[0].add_(5.0)
    again = mixed.sample()
    expected = stage_reward(disc, again["next", "observation"], again["next", "stage"], "drs")
    torch.testing.assert_close(again["next", "reward"], expected.reshape(-1, 1))
    assert isinstance(mixed, DemoMixedReplay) and mixed.storage is rb.storage


def test_demo_rows_without_a_sample_time_reward_keep_the_reward_they_carry():
    """The env's own reward (no transform): the demo rows' recorded reward, never a filled 0."""
    env = _env()
    agent = SACAgent(12, env.action_spec_unbatched, hidden=8, depth=1)
    rb = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=4)  # no reward transform
    keys = replay_keys(agent.loss, rb)
    assert ("next", "reward") in keys
    demos = make_demos(3)
    demos["next", "reward"] = torch.arange(demos.shape[0], dtype=torch.float32).reshape(-1, 1) + 1
    mixed = make_demo_replay(demos, env, rb, keys, None, batch_size=5)
    stored = mixed.demo_buffer[:]
    torch.testing.assert_close(stored["next", "reward"], demos["next", "reward"])
    assert stored["next", "reward"].shape == (demos.shape[0], 1)
    assert (mixed.demo_buffer.sample()["next", "reward"] >= 1).all()
    with pytest.raises(ValueError, match=r"transform is None and the demos carry no"):
        make_demo_replay(demos.exclude(("next", "reward")), env, rb, keys, None, batch_size=5)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["algo.demo_ratio=1.0"], r"'algo.demo_ratio': expected a number in \[0, 1\)"),
        (["algo.demo_ratio=-0.5"], r"'algo.demo_ratio': expected a number in \[0, 1\)"),
        (["algo.demo_ratio=0.5"], r"'demos': expected a demo file, since algo.demo_ratio=0.5"),
    ],
)
def test_demo_ratio_config_errors(overrides, match):
    with pytest.raises(ConfigError, match=match):
        validate_config(_cfg("learn", "reward=drs", *overrides))


def test_demo_ratio_with_the_envs_own_reward_needs_h5_demos_with_rewards():
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(
            "reuse",
            [
                "task=point_pick_place_test",
                "algo=sac_cpu",
                "reward=dense",
                "demos=x.pt",
                "algo.demo_ratio=0.5",
            ],
        )
    with pytest.raises(ConfigError, match=r"'demos'.*\.h5 trajectory file.*got 'x\.pt'") as err:
        validate_config(cfg)
    # a point family writes .pt demos and has no --reward-mode: the fix says so
    assert "own demo writer" in str(err.value) and "reward=sparse_stages" in str(err.value)


def test_off_by_default_samples_the_agents_buffer_itself():
    cfg = _cfg("learn")
    assert cfg.algo.demo_ratio == 0.0
    env = _env()
    agent, rb = _agent_and_rb(env)
    assert make_demo_sampling(cfg, env, agent, rb, None) is rb
    assert make_reward_transform(cfg, None) is None


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def test_learning_run_with_demo_ratio_trains_resumes_and_logs_the_demo_reward(tmp_path, capsys):
    demos = tmp_path / "demos.pt"
    torch.save(make_demos(20).to_dict(), demos)
    run = tmp_path / "run"
    common = [f"demos={demos}", "algo.demo_ratio=0.5", "checkpoint.every=512"]
    train(_cfg("learn", *common, "total_steps=1536"), run)
    out = capsys.readouterr().out
    assert "demo transitions -> the agent's replay (32 of 64 rows per update" in out
    train(_cfg("learn", *common, "total_steps=3072", "resume=true"), run)
    out = capsys.readouterr().out
    assert "resumed from" in out and "demo transitions -> the agent's replay" in out
    rows = [r for r in _rows(run) if r.get("train/sampled_reward_demo")]
    assert rows and int(float(rows[-1]["step"])) >= 3072
    # the DrS reward is in (-2 - 1/9, -1]; demo rows (every stage, success included) reach higher
    demo = [float(r["train/sampled_reward_demo"]) for r in rows]
    agent = [float(r["train/sampled_reward"]) for r in rows]
    assert all(-2.12 < d <= -1.0 for d in demo)
    assert sum(demo) / len(demo) > sum(agent) / len(agent)


def test_reuse_run_with_the_sparse_reward_from_stages_trains_on_demo_rows(tmp_path, capsys):
    demos = tmp_path / "demos.pt"
    torch.save(make_demos(20).to_dict(), demos)
    run = tmp_path / "run"
    overrides = ["reward=sparse_stages", f"demos={demos}", "algo.demo_ratio=0.5"]
    tiny = [a for a in TINY if not a.startswith("reward.")]  # no discriminator here
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose("reuse", overrides=[*tiny, *overrides, "total_steps=1536"])
    train(cfg, run)
    assert "demo transitions -> the agent's replay" in capsys.readouterr().out
    rows = [r for r in _rows(run) if r.get("train/sampled_reward_demo")]
    # each demo ends in one success row: the demo rows' mean reward is in (0, 1)
    demo = [float(r["train/sampled_reward_demo"]) for r in rows]
    agent = [float(r["train/sampled_reward"]) for r in rows]
    assert rows and all(0 < d < 1 for d in demo)
    assert all(0 <= a <= 1 for a in agent) and sum(demo) > sum(agent)
