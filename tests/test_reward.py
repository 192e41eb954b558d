from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs
from walk_env import WalkEnv

from torchrl_drs import (
    DiscriminatorLoss,
    StageBuffers,
    StageDiscriminator,
    StageIndicatorTransform,
    StageRewardTransform,
    stage_reward,
)


def _constant_disc(n_stages: int, logits: list[float], obs_dim: int = 2) -> StageDiscriminator:
    """A discriminator whose head k outputs logits[k] everywhere (zero first layer)."""
    disc = StageDiscriminator(obs_dim, n_stages)
    state = {k: torch.zeros_like(v) for k, v in disc.state_dict().items()}
    state["bias2"] = torch.tensor(logits).unsqueeze(-1)
    disc.load_state_dict(state)
    return disc


@pytest.mark.parametrize("n_stages", [1, 2, 3])
def test_drs_values_by_hand(n_stages):
    logits = [0.5, -1.0, 2.0][:n_stages]
    disc = _constant_disc(n_stages, logits)
    obs = torch.zeros(n_stages + 1, 2)
    stage = torch.arange(n_stages + 1)
    # untrained heads: h = 0
    untrained = stage_reward(disc, obs, stage).squeeze(-1)
    expected = [3 * k / (3 * n_stages) - 2 for k in range(n_stages + 1)]
    assert untrained.tolist() == pytest.approx(expected)
    disc.trained.fill_(True)
    trained = stage_reward(disc, obs, stage).squeeze(-1)
    expected = [(3 * k + math.tanh(logits[k])) / (3 * n_stages) - 2 for k in range(n_stages)] + [
        -1.0
    ]
    assert trained.tolist() == pytest.approx(expected, abs=1e-6)
    assert trained[-1].item() == -1.0
    # only some heads trained
    disc.trained.zero_()
    disc.trained[0] = True
    partial = stage_reward(disc, obs, stage).squeeze(-1)
    assert partial[0].item() == pytest.approx((math.tanh(0.5)) / (3 * n_stages) - 2, abs=1e-6)
    if n_stages > 1:
        assert partial[1].item() == pytest.approx(3 / (3 * n_stages) - 2, abs=1e-6)


def test_other_formulations_by_hand():
    disc = _constant_disc(2, [1.0, -0.5])
    disc.trained.fill_(True)
    obs, stage = torch.zeros(3, 2), torch.tensor([[0], [1], [2]])
    s = math.tanh(1.0) + math.tanh(-0.5)
    assert stage_reward(disc, obs, stage, "sum_tanh").squeeze(-1).tolist() == pytest.approx([s] * 3)
    assert stage_reward(disc, obs, stage, "semi_sparse").squeeze(-1).tolist() == [0.0, 1.0, 2.0]
    assert stage_reward(disc, obs, stage, "stage_offset").squeeze(-1).tolist() == pytest.approx(
        [-2, -1.5, -1]
    )
    assert stage_reward(disc, obs, stage, "sparse_stages").squeeze(-1).tolist() == [0.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="Unknown reward formulation 'nope'"):
        stage_reward(disc, obs, stage, "nope")
    with pytest.raises(ValueError, match=r"stage values must be in 0..2"):
        stage_reward(disc, obs, torch.tensor([0, 1, 3]))


@settings(max_examples=40, deadline=None)
@given(
    n_stages=st.integers(1, 4),
    seed=st.integers(0, 2**31 - 1),
    scale=st.floats(0.1, 100.0),
    trained_bits=st.integers(0, 15),
)
def test_stage_bands_strictly_increase(n_stages, seed, scale, trained_bits):
    gen = torch.Generator().manual_seed(seed)
    disc = StageDiscriminator(obs_dim=5, n_stages=n_stages)
    with torch.no_grad():
        for p in disc.parameters():
            p.copy_(torch.randn(p.shape, generator=gen) * scale)
    disc.trained.copy_(torch.tensor([(trained_bits >> k) & 1 == 1 for k in range(n_stages)]))
    obs = torch.randn(256, 5, generator=gen) * scale
    rewards = [
        stage_reward(disc, obs, torch.full((256,), k)).squeeze(-1) for k in range(n_stages + 1)
    ]
    for k in range(n_stages):
        assert rewards[k].max() < rewards[k + 1].min()
        assert rewards[k].min() >= -2 - 1 / (3 * n_stages)  # tanh saturates to -1 in float32
    assert torch.all(rewards[n_stages] == -1.0)


def _env_with_reward(disc):
    env = TransformedEnv(WalkEnv(num_envs=2), StageIndicatorTransform({"passed_a": "passed_a"}))
    env.append_transform(StageRewardTransform(disc))
    return env


def test_env_path_and_buffer_path_agree_and_follow_updates():
    torch.manual_seed(0)
    disc = StageDiscriminator(obs_dim=3, n_stages=2)
    disc.trained.fill_(True)
    env = _env_with_reward(disc)
    check_env_specs(env)
    assert env.reward_spec.shape == (2, 1)
    roll = env.rollout(
        30,
        policy=lambda td: td.set("action", torch.rand(2, 1) * 2 - 0.6),
        break_when_any_done=False,
    )
    env_reward = roll["next", "reward"].clone()
    expected = stage_reward(disc, roll["next", "observation"], roll["next", "stage"])
    assert torch.allclose(env_reward, expected)
    assert not env_reward.requires_grad

    rb = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=60)
    rb.append_transform(StageRewardTransform(disc))
    flat = roll.reshape(-1).clone()
    flat["next", "reward"].zero_()  # the stored reward is never trusted
    rb.extend(flat)
    sample = rb.sample()
    recomputed = stage_reward(disc, sample["next", "observation"], sample["next", "stage"])
    assert torch.allclose(sample["next", "reward"], recomputed)
    # sample the same rows again through the storage, compare with the env path
    idx = torch.arange(60)
    again = rb[idx]
    assert torch.allclose(again["next", "reward"], env_reward.reshape(-1, 1))

    # one discriminator step changes the buffer path's reward for the same rows
    buffers = StageBuffers(n_stages=2)
    buffers.extend(roll)
    buffers.add_demos(roll[:, -3:])
    opt = torch.optim.Adam(disc.parameters(), lr=0.1)
    out = DiscriminatorLoss(disc)(buffers.sample(64))
    opt.zero_grad()
    out["loss_discriminator"].backward()
    opt.step()
    disc.mark_trained(out["active_heads"])
    after = rb[idx]["next", "reward"]
    assert not torch.allclose(after, env_reward.reshape(-1, 1))
    assert torch.allclose(
        after, stage_reward(disc, flat["next", "observation"], flat["next", "stage"])
    )


def test_reward_transform_missing_key_is_clear():
    disc = StageDiscriminator(obs_dim=3, n_stages=1)
    t = StageRewardTransform(disc)
    with pytest.raises(KeyError, match="StageIndicatorTransform"):
        t(
            TensorDict(
                next=TensorDict(observation=torch.zeros(2, 3), batch_size=[2]), batch_size=[2]
            )
        )


def test_logits_match_every_head_evaluated_alone():
    # StageDiscriminator.logits evaluates the heads as one matmul; each column must be
    # that head's own Linear -> Sigmoid -> Linear (leading batch dims included).
    torch.manual_seed(0)
    disc = StageDiscriminator(obs_dim=5, n_stages=3, hidden=4)
    obs = torch.randn(2, 7, 5)
    got = disc.logits(obs)
    assert got.shape == (2, 7, 3)
    for k in range(3):
        head = torch.nn.Sequential(torch.nn.Linear(5, 4), torch.nn.Sigmoid(), torch.nn.Linear(4, 1))
        head.load_state_dict(disc.head_state_dict(k))
        torch.testing.assert_close(got[..., k], head(obs).squeeze(-1))


def test_sparse_stages_is_the_envs_sparse_reward_along_real_episodes():
    from torchrl_drs.envs.toy.point_pick_place import make_demos

    # scripted successes plus the failed steps before them, in the env's own sparse mode
    demos = make_demos(6, reward_mode="sparse", max_steps=60)
    nxt = demos["next"]
    ours = stage_reward(
        StageDiscriminator(12, 3), nxt["observation"], nxt["stage"], "sparse_stages"
    )
    env_reward = nxt["reward"].reshape(ours.shape).to(torch.float32)
    assert int(env_reward.sum()) == 6 and len(env_reward) > 60  # both values occur
    assert torch.equal(ours, env_reward)
