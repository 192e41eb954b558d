"""The reward diagnostics on constructed cases with known answers, and on the point family."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_drs import DiscriminatorLoss, StageDiscriminator
from torchrl_drs.diagnostics import (
    episodes_padded,
    first_row_separability,
    first_rows,
    head_accuracy,
    head_logit_range,
    head_saturation,
    kendall_tau_with_time,
    reward_rises,
)


def _constant_heads(obs_dim: int, logits: list[float]) -> StageDiscriminator:
    """A trained discriminator whose head k outputs ``logits[k]`` on every state."""
    disc = StageDiscriminator(obs_dim, len(logits), hidden=8)
    state = disc.state_dict()
    state["weight2"].zero_()
    state["bias2"][:, 0] = torch.tensor(logits)
    disc.load_state_dict(state)
    return disc.mark_all_trained()


def _threshold_head(n_stages: int = 1) -> StageDiscriminator:
    """Heads with ``D(x) = 2 sigmoid(10 x_0) - 1``: positive exactly where ``x_0 > 0``."""
    disc = StageDiscriminator(obs_dim=2, n_stages=n_stages, hidden=4)
    state = disc.state_dict()
    state["weight1"].zero_()
    state["weight1"][..., 0] = 10.0
    state["bias1"].zero_()
    state["weight2"].fill_(2.0 / 4)
    state["bias2"].fill_(-1.0)
    disc.load_state_dict(state)
    return disc.mark_all_trained()


# ------------------------------------------------------------------- saturation
def test_constant_very_negative_head_is_fully_saturated():
    disc = _constant_heads(5, [-50.0, 0.0, 3.0])
    obs = torch.randn(64, 5)
    assert head_saturation(disc, obs).tolist() == [1.0, 0.0, 0.0]
    # -2.65 is just past tol=0.01 (tanh(-2.65) = -0.9900...); -2.6 is not
    assert head_saturation(_constant_heads(5, [-2.65]), obs).item() == 1.0
    assert head_saturation(_constant_heads(5, [-2.6]), obs).item() == 0.0
    assert head_saturation(_constant_heads(5, [-2.6]), obs, tol=0.02).item() == 1.0


def test_saturation_per_stage_uses_only_the_states_at_the_heads_stage():
    disc = _threshold_head(n_stages=2)
    state = disc.state_dict()
    state["bias2"][1] = -50.0  # head 1 saturated everywhere
    state["bias2"][0] = -10.0
    state["weight2"][0] *= 10.0  # head 0: D = 20 sigmoid(10 x) - 10: saturated at x << 0 only
    disc.load_state_dict(state)
    obs = torch.tensor([[-5.0, 0.0], [-5.0, 0.0], [5.0, 0.0], [5.0, 0.0], [5.0, 0.0]])
    stage = torch.tensor([0, 0, 0, 1, 2])
    # head 0 on stage-0 states: 2 of 3 saturated; head 1 on the one stage-1 state
    torch.testing.assert_close(head_saturation(disc, obs, stage), torch.tensor([2 / 3, 1.0]))
    torch.testing.assert_close(
        head_saturation(disc, obs, stage.unsqueeze(-1)), head_saturation(disc, obs, stage)
    )
    assert head_saturation(disc, obs, torch.full((5,), 2)).isnan().all()
    # batched leading dims are flattened
    torch.testing.assert_close(
        head_saturation(disc, obs.reshape(1, 5, 2), stage.reshape(1, 5)),
        head_saturation(disc, obs, stage),
    )


def test_untrained_heads_are_never_saturated_and_fresh_heads_are_not():
    disc = _constant_heads(3, [-50.0, -50.0])
    disc.trained[1] = False  # the reward uses 0 for it
    assert head_saturation(disc, torch.randn(10, 3)).tolist() == [1.0, 0.0]
    torch.manual_seed(0)
    fresh = StageDiscriminator(12, 3).mark_all_trained()  # logits near 0
    assert head_saturation(fresh, torch.randn(500, 12)).max() == 0.0


def test_logit_range():
    disc = _threshold_head()
    obs = torch.tensor([[-1.0, 0.0], [0.0, 3.0], [1.0, 0.0]])
    lo, hi = head_logit_range(disc, obs)[0].tolist()
    assert lo == pytest.approx(2 * torch.sigmoid(torch.tensor(-10.0)).item() - 1)
    assert hi == pytest.approx(2 * torch.sigmoid(torch.tensor(10.0)).item() - 1)
    assert head_logit_range(disc, obs, torch.tensor([1, 1, 1])).isnan().all()
    assert head_logit_range(disc, obs[:0]).isnan().all()


# --------------------------------------------------------------------- accuracy
def test_head_accuracy_matches_the_losss_accuracy_and_takes_any_counts():
    disc = _threshold_head(n_stages=2)
    success = torch.tensor([[[1.0, 0.0], [2.0, 0.0], [-1.0, 0.0]], [[1.0, 0.0]] * 3])
    failure = torch.tensor([[[-1.0, 0.0]] * 3, [[1.0, 0.0], [-1.0, 0.0], [-3.0, 0.0]]])
    acc = head_accuracy(disc, success, failure)
    torch.testing.assert_close(acc, torch.tensor([0.5 * (2 / 3 + 1), 0.5 * (1 + 2 / 3)]))
    batch = TensorDict(
        success=TensorDict(observation=success, batch_size=[2, 3]),
        failure=TensorDict(observation=failure, batch_size=[2, 3]),
        batch_size=[2, 3],
    )
    disc.done.zero_()
    torch.testing.assert_close(DiscriminatorLoss(disc)(batch)["accuracy_per_head"], acc)
    disc.done.fill_(True)  # a frozen artifact: the loss reports NaN, head_accuracy does not
    assert DiscriminatorLoss(disc)(batch)["accuracy_per_head"].isnan().all()
    torch.testing.assert_close(head_accuracy(disc, success, failure), acc)
    assert head_accuracy(disc, success, failure[:, :1]).shape == (2,)


# ------------------------------------------------------------- episode helpers
def test_first_rows_and_padding():
    td = TensorDict(
        {
            "episode": torch.tensor([3, 3, 3, 0, 0, 7]),
            ("next", "observation"): torch.arange(12.0).reshape(6, 2),
        },
        batch_size=[6],
    )
    torch.testing.assert_close(first_rows(td), torch.tensor([[0.0, 1.0], [6.0, 7.0], [10.0, 11.0]]))
    padded = episodes_padded(td["next", "observation"], td["episode"])
    assert padded.shape == (3, 3, 2)
    torch.testing.assert_close(padded[1, :2], td["next", "observation"][3:5])
    assert padded[1, 2].isnan().all() and padded[2, 1:].isnan().all()


# ------------------------------------------------------------------ rank trend
def _tau_reference(r: list[float], s: list[int] | None) -> float:
    num, pairs = 0, 0
    for i in range(len(r)):
        for j in range(i + 1, len(r)):
            if s is not None and s[i] != s[j]:
                continue
            pairs += 1
            num += (r[j] > r[i]) - (r[j] < r[i])
    return num / pairs if pairs else math.nan


def test_kendall_tau_matches_a_pairwise_reference_on_ragged_episodes():
    g = torch.Generator().manual_seed(0)
    lengths = [1, 2, 5, 9, 30]
    rewards = [torch.randint(0, 4, (n,), generator=g).float() for n in lengths]  # with ties
    stages = [torch.randint(0, 3, (n,), generator=g) for n in lengths]
    got = kendall_tau_with_time(rewards).tolist()
    want = [_tau_reference(r.tolist(), None) for r in rewards]
    assert got == pytest.approx(want, nan_ok=True)
    got = kendall_tau_with_time(rewards, stages).tolist()
    want = [_tau_reference(r.tolist(), s.tolist()) for r, s in zip(rewards, stages, strict=True)]
    assert got == pytest.approx(want, nan_ok=True)
    scipy_stats = pytest.importorskip("scipy.stats")
    r = torch.randn(40, generator=g)  # no ties: tau-a = tau-b
    assert kendall_tau_with_time([r]).item() == pytest.approx(
        scipy_stats.kendalltau(range(40), r.numpy()).statistic
    )


def test_reward_rises():
    rising = torch.tensor([-2.1, -2.05, -2.0, -1.6, -1.5])
    flat = torch.full((5,), -2.111)
    falling = rising.flip(0)
    assert reward_rises([rising, flat, falling, rising]) == 0.5
    padded = torch.stack([rising, flat, falling, rising])
    assert reward_rises(padded) == 0.5
    padded[0, 3:] = math.nan  # padding is ignored
    assert reward_rises(padded) == 0.5
    assert math.isnan(reward_rises([torch.tensor([1.0])]))
    # stage jumps up, the head's term falls within each stage
    r = torch.tensor([[-2.0, -2.1, -1.6, -1.7]])
    s = torch.tensor([[0, 0, 1, 1]])
    assert reward_rises(r) == 1.0 and reward_rises(r, s) == 0.0
    assert reward_rises(r, s, at_stage=1) == 0.0 and math.isnan(reward_rises(r, s, at_stage=2))
    with pytest.raises(ValueError, match="at_stage needs stages"):
        reward_rises(r, at_stage=0)


# ------------------------------------------------------------------ separability
def test_separability_of_identical_and_of_clearly_different_sets():
    g = torch.Generator().manual_seed(1)
    a, b = torch.randn(300, 12, generator=g), torch.randn(300, 12, generator=g)
    assert first_row_separability(a, b) < 0.65
    shifted = torch.randn(300, 12, generator=g)
    shifted[:, 6] += 5.0  # one dimension the demonstrator always pushes
    assert first_row_separability(shifted, b) > 0.9
    saturated = torch.randn(300, 12, generator=g)
    saturated[:, 6:8] = torch.sign(saturated[:, 6:8])  # saturated commands (+-1)
    scale = torch.rand(300, 12, generator=g) * 2 - 1  # the agent's: uniform in [-1, 1]
    assert first_row_separability(saturated[:, 6:8], scale[:, 6:8]) > 0.9


def test_separability_is_seeded_and_leaves_the_global_rng_alone():
    g = torch.Generator().manual_seed(2)
    a, b = torch.randn(40, 3, generator=g), torch.randn(30, 3, generator=g) + 1.0
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    x = first_row_separability(a, b, steps=50, seed=4)
    assert torch.equal(torch.random.get_rng_state(), before)
    assert first_row_separability(a, b, steps=50, seed=4) == x
    with pytest.raises(ValueError, match="at least 2 demo rows"):
        first_row_separability(a[:1], b)
    with pytest.raises(ValueError, match="features"):
        first_row_separability(a, b[:, :2])


def test_separability_of_the_point_familys_scripted_demos(capsys):
    """Scripted demos' first next-states vs those after one uniform random action (measured)."""
    from torchrl.envs import TransformedEnv

    from torchrl_drs import StageIndicatorTransform
    from torchrl_drs.envs.toy.point_pick_place import FAMILY, PointPickPlaceEnv, make_demos

    demo = first_rows(make_demos(20, seed=0))
    env = TransformedEnv(
        PointPickPlaceEnv(256, variant="train", seed=1),
        StageIndicatorTransform(dict(FAMILY.indicators), success_key=FAMILY.success_key),
    )
    torch.manual_seed(0)
    agent = env.rollout(1, break_when_any_done=False)["next", "observation"][:, 0]
    assert demo.shape == (20, 12) and agent.shape == (256, 12)
    sep = first_row_separability(demo, agent)
    with capsys.disabled():
        print(f"\n[point_pick_place] first-row separability, 20 demos vs 256 random: {sep:.3f}")
    assert 0.0 <= sep <= 1.0


def test_the_learning_phase_warns_once_on_a_head_saturated_while_nothing_passed_its_stage(capsys):
    from torchrl_drs import HeadEarlyStop, StageBuffers
    from torchrl_drs.builders import RewardLearning

    disc = StageDiscriminator(3, 1)
    state = disc.state_dict()
    state["bias2"][0] = -50.0  # tanh(D_0) = -1 everywhere
    disc.load_state_dict(state)
    disc.mark_all_trained()
    learning = RewardLearning(
        disc,
        StageBuffers(1),
        DiscriminatorLoss(disc),
        torch.optim.Adam(disc.parameters()),
        HeadEarlyStop(1, min_episodes=1),
        batch_size=4,
    )
    learning.route(
        TensorDict(
            next=TensorDict(
                observation=torch.randn(2, 2, 3),
                stage=torch.tensor([[[0], [0]], [[0], [1]]]),
                done=torch.tensor([[[False], [True]], [[False], [True]]]),
                batch_size=[2, 2],
            ),
            batch_size=[2, 2],
        )
    )
    nothing_passed = {"train/success_rate": 0.0}
    assert learning.end_window(nothing_passed)["disc/saturated_head0"] == 1.0
    assert (
        "warning: discriminator head 0 is saturated: its reward term is at the floor on 100%"
        in capsys.readouterr().err
    )
    learning.end_window(nothing_passed)
    assert "saturated" not in capsys.readouterr().err  # once per head and run
    passed = RewardLearning(
        disc,
        learning.buffers,
        DiscriminatorLoss(disc),
        torch.optim.Adam(disc.parameters()),
        HeadEarlyStop(1, min_episodes=1),
        batch_size=4,
    )
    assert passed.end_window({"train/success_rate": 0.5})["disc/saturated_head0"] == 1.0
    assert "saturated" not in capsys.readouterr().err  # saturated, but episodes pass its stage
