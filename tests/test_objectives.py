from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_drs import DiscriminatorLoss, HeadEarlyStop, StageBuffers, StageDiscriminator


def test_trains_heads_to_high_accuracy_on_separable_toy():
    torch.manual_seed(0)
    n_stages, dim = 3, 4
    buffers = StageBuffers(n_stages=n_stages)
    # B_j holds states whose first feature is j (+ noise): every head k has a threshold at k + 0.5
    for j in range(n_stages + 1):
        obs = torch.randn(500, dim) * 0.2
        obs[:, 0] += j
        if j == n_stages:
            buffers.add_demos(TensorDict(next=TensorDict(observation=obs), batch_size=[500]))
        else:
            td = TensorDict(
                next=TensorDict(
                    observation=obs,
                    stage=torch.full((500, 1), j),
                    done=torch.arange(500).eq(499).unsqueeze(-1),
                ),
                batch_size=[500],
            )
            buffers.extend(td)
    assert buffers.sizes == [500] * 4
    disc = StageDiscriminator(dim, n_stages)
    loss_fn = DiscriminatorLoss(disc)
    opt = torch.optim.Adam(disc.parameters(), lr=3e-3)
    for _ in range(300):
        out = loss_fn(buffers.sample(256))
        opt.zero_grad()
        out["loss_discriminator"].backward()
        opt.step()
    with torch.no_grad():
        out = loss_fn(buffers.sample(1024))
    assert out["accuracy_per_head"].min() > 0.95, out["accuracy_per_head"]
    assert disc.trained.all()
    assert out["active_heads"].all()


def test_skips_heads_without_data_and_done_heads():
    disc = StageDiscriminator(2, 3)
    loss_fn = DiscriminatorLoss(disc)
    disc.done[2] = True
    has = torch.tensor([True, False, True])
    batch = TensorDict(
        success=TensorDict(observation=torch.randn(3, 5, 2), batch_size=[3, 5]),
        failure=TensorDict(observation=torch.randn(3, 5, 2), batch_size=[3, 5]),
        has_data=has[:, None].expand(3, 5),
        batch_size=[3, 5],
    )
    with torch.no_grad():
        out = loss_fn(batch)
    assert out["active_heads"].tolist() == [True, False, False]
    assert out["skipped_no_data"].tolist() == [False, True, False]
    assert out["skipped_done"].tolist() == [False, False, True]
    assert out["loss_per_head"][1:].tolist() == [0.0, 0.0]
    assert torch.isnan(out["accuracy_per_head"][1:]).all()
    assert not disc.trained.any()  # no gradient -> nothing marked
    out = loss_fn(batch)
    out["loss_discriminator"].backward()
    assert disc.trained.tolist() == [True, False, False]
    # only head 0's parameters receive a gradient
    assert disc.weight1.grad[0].abs().sum() > 0
    assert disc.weight1.grad[1:].abs().sum() == 0


def test_bad_layout_and_set_keys():
    disc = StageDiscriminator(2, 2)
    loss_fn = DiscriminatorLoss(disc)
    bad = TensorDict(
        success=TensorDict(observation=torch.zeros(3, 4, 2), batch_size=[3, 4]),
        failure=TensorDict(observation=torch.zeros(3, 4, 2), batch_size=[3, 4]),
        batch_size=[3, 4],
    )
    with pytest.raises(ValueError, match=r"\[K=2, N, obs_dim\]"):
        loss_fn(bad)
    loss_fn.set_keys(success_observation="pos", failure_observation="neg")
    td = TensorDict(pos=torch.ones(2, 4, 2), neg=-torch.ones(2, 4, 2), batch_size=[2, 4])
    assert loss_fn(td)["active_heads"].all()
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss_fn.set_keys(bogus="x")


def test_head_early_stop_windows():
    stop = HeadEarlyStop(n_stages=3, threshold=0.95, min_episodes=10)
    stop.update(torch.tensor([3] * 5))
    assert stop.end_window().tolist() == [False, False, False]  # too few episodes: carried over
    stop.update(torch.tensor([1] * 5))
    assert stop.end_window().tolist() == [
        True,
        False,
        False,
    ]  # 10/10 reached 1, 5/10 reached 2 and 3
    assert stop.reach_rates.tolist() == pytest.approx([1.0, 0.5, 0.5])
    stop.update(torch.tensor([3] * 19 + [0]))  # exactly 0.95 is not "more than"
    assert stop.end_window().tolist() == [True, False, False]
    stop.update(torch.tensor([3] * 20))
    assert stop.end_window().tolist() == [True, True, True]
    stop.update(torch.tensor([0] * 20))  # done is permanent
    assert stop.end_window().all()
    disc = StageDiscriminator(2, 3)
    stop.apply(disc)
    assert disc.done.all()
    restored = HeadEarlyStop(3)
    restored.load_state_dict(stop.state_dict())
    assert restored.done.all()
