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
        disc.mark_trained(out["active_heads"])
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
    assert not disc.trained.any()  # the loss changes no state (the caller marks after stepping)
    disc.mark_trained(out["active_heads"])
    assert disc.trained.tolist() == [True, False, False]
    # only head 0's parameters receive a gradient; the others none at all (not zeros)
    for params in (disc.w1, disc.b1, disc.w2, disc.b2):
        assert params[0].grad.abs().sum() > 0
        assert params[1].grad is None and params[2].grad is None


@pytest.mark.parametrize("n_success, n_failure", [(6, 6), (4, 9)])
def test_loss_gradients_and_accuracy_match_per_head_bce_written_out(n_success, n_failure):
    # each head's BCE written out on its own: 0.5 * (BCE(success, 1) + BCE(failure, 0)),
    # with sides of different sizes too (a batch of batch size [K] holds both)
    torch.manual_seed(3)
    k, dim = 3, 4
    disc = StageDiscriminator(dim, k)
    disc.done[2] = True  # a done head: no loss, no gradient
    success, failure = torch.randn(k, n_success, dim), torch.randn(k, n_failure, dim) + 0.5
    batch = TensorDict(
        success=TensorDict(observation=success, batch_size=[k, n_success]),
        failure=TensorDict(observation=failure, batch_size=[k, n_failure]),
        batch_size=[k],
    )
    out = DiscriminatorLoss(disc)(batch)
    out["loss_discriminator"].backward()
    got = [p.grad.clone() for p in disc.parameters() if p.grad is not None]

    disc.zero_grad(set_to_none=True)
    bce = torch.nn.functional.binary_cross_entropy_with_logits
    per_head, acc = [], []
    for j in range(k):
        z_s = torch.sigmoid(success[j] @ disc.w1[j].T + disc.b1[j]) @ disc.w2[j].T + disc.b2[j]
        z_f = torch.sigmoid(failure[j] @ disc.w1[j].T + disc.b1[j]) @ disc.w2[j].T + disc.b2[j]
        per_head.append(0.5 * (bce(z_s, torch.ones_like(z_s)) + bce(z_f, torch.zeros_like(z_f))))
        acc.append(0.5 * ((z_s > 0).float().mean() + (z_f < 0).float().mean()))
    sum(per_head[:2]).backward()
    want = [p.grad for p in disc.parameters() if p.grad is not None]

    torch.testing.assert_close(
        out["loss_discriminator"], sum(per_head[:2]).detach(), rtol=1e-6, atol=1e-7
    )
    torch.testing.assert_close(out["loss_per_head"][:2], torch.stack(per_head[:2]).detach())
    assert out["loss_per_head"][2] == 0
    torch.testing.assert_close(out["accuracy_per_head"][:2], torch.stack(acc[:2]))
    assert torch.isnan(out["accuracy_per_head"][2])
    assert len(got) == len(want) == 8  # heads 0 and 1, 4 tensors each
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-7)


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
    disc = StageDiscriminator(2, 3).mark_trained(torch.ones(3, dtype=torch.bool))
    stop.apply(disc)
    assert disc.done.all()
    restored = HeadEarlyStop(3)
    restored.load_state_dict(stop.state_dict())
    assert restored.done.all()


def _head_batch(n_stages: int, has: list[bool], gen: torch.Generator) -> TensorDict:
    return TensorDict(
        success=TensorDict(
            observation=torch.randn(n_stages, 16, 3, generator=gen) + 1, batch_size=[n_stages, 16]
        ),
        failure=TensorDict(
            observation=torch.randn(n_stages, 16, 3, generator=gen) - 1, batch_size=[n_stages, 16]
        ),
        has_data=torch.tensor(has)[:, None].expand(n_stages, 16),
        batch_size=[n_stages, 16],
    )


def _step(loss_fn, opt, batch) -> None:
    out = loss_fn(batch)
    opt.zero_grad(set_to_none=True)
    out["loss_discriminator"].backward()
    opt.step()
    loss_fn.discriminator.mark_trained(out["active_heads"])


@pytest.mark.parametrize("fused", [False, True])
def test_a_done_head_is_untouched_bit_for_bit_by_a_plain_adam(fused):
    # the README's own loop: torch.optim.Adam(disc.parameters()) over all heads
    gen = torch.Generator().manual_seed(0)
    disc = StageDiscriminator(3, 2, hidden=8)
    loss_fn = DiscriminatorLoss(disc)
    opt = torch.optim.Adam(disc.parameters(), lr=3e-4, fused=fused)
    for _ in range(20):
        _step(loss_fn, opt, _head_batch(2, [True, True], gen))
    disc.done[1] = True
    frozen = disc.head_state_dict(1)
    for _ in range(300):  # Adam's moments of head 1 are non-zero: it would drift on them
        _step(loss_fn, opt, _head_batch(2, [True, True], gen))
    after = disc.head_state_dict(1)
    assert all(torch.equal(frozen[k], after[k]) for k in frozen)
    assert not torch.equal(disc.head_state_dict(0)["0.weight"], frozen["0.weight"])


def test_a_late_head_gets_adam_steps_of_its_own():
    gen = torch.Generator().manual_seed(1)
    lr = 3e-4
    disc = StageDiscriminator(3, 2, hidden=8)
    loss_fn = DiscriminatorLoss(disc)
    opt = torch.optim.Adam(disc.parameters(), lr=lr)
    for _ in range(2000):  # head 1 has no data yet
        _step(loss_fn, opt, _head_batch(2, [True, False], gen))
    assert not disc.trained[1]
    before = disc.head_state_dict(1)
    _step(loss_fn, opt, _head_batch(2, [True, True], gen))
    # its first step is Adam's first step (bias-corrected from 1): every coordinate moves
    # by lr (1.35x lr and growing to ~6x under a shared step count of 2000)
    moved = max((disc.head_state_dict(1)[k] - before[k]).abs().max().item() for k in before)
    assert moved == pytest.approx(lr, rel=1e-3)
    assert opt.state[disc.w1[1]]["step"].item() == 1
    assert opt.state[disc.w1[0]]["step"].item() == 2001
    assert disc.trained.tolist() == [True, True]


def _buffers_with_a_nan_episode() -> StageBuffers:
    """One head's buffers: 4 demo rows on the success side, a failed episode of NaN states."""
    buffers = StageBuffers(1)
    buffers.add_demos(TensorDict(next=TensorDict(observation=torch.ones(4, 2)), batch_size=[4]))
    episode = TensorDict(
        next=TensorDict(
            observation=torch.full((4, 2), float("nan")),
            stage=torch.zeros(4, 1, dtype=torch.long),
            done=torch.arange(4).eq(3).unsqueeze(-1),
        ),
        batch_size=[4],
    )
    buffers.extend(episode)
    return buffers


def test_the_loss_changes_no_state_and_a_non_finite_step_marks_nothing():
    from torchrl_drs.trainer import discriminator_step

    disc, buffers = StageDiscriminator(2, 1), _buffers_with_a_nan_episode()
    opt = torch.optim.Adam(disc.parameters())
    with pytest.raises(FloatingPointError):
        discriminator_step(DiscriminatorLoss(disc), opt, buffers, 8)
    assert not disc.trained.any()  # no step happened


def test_early_stop_never_freezes_a_head_that_never_trained():
    stop = HeadEarlyStop(2, threshold=0.5, min_episodes=1)
    stop.update(torch.tensor([2, 2]))
    stop.end_window()
    disc = StageDiscriminator(2, 2)
    disc.mark_trained(torch.tensor([True, False]))
    stop.apply(disc)
    assert disc.done.tolist() == [True, False]


def test_no_step_when_every_head_with_data_is_done():
    from torchrl_drs.objectives import discriminator_step

    # K=2: head 0 has data and is done; head 1 has no data yet (nothing past stage 1)
    disc = StageDiscriminator(2, 2)
    buffers = StageBuffers(2)
    episode = TensorDict(
        next=TensorDict(
            observation=torch.randn(4, 2),
            stage=torch.tensor([[0], [1], [1], [1]]),
            done=torch.arange(4).eq(3).unsqueeze(-1),
        ),
        batch_size=[4],
    )
    buffers.extend(episode)
    buffers.extend(episode.clone().set(("next", "stage"), torch.zeros(4, 1, dtype=torch.long)))
    assert buffers.has_data().tolist() == [True, False]
    disc.done[0] = True
    opt = torch.optim.Adam(disc.parameters())
    assert discriminator_step(DiscriminatorLoss(disc), opt, buffers, 8) is None  # no crash


def test_a_guarded_non_finite_step_is_skipped_on_the_device_and_reported_once():
    """With a fused Adam and a NonFiniteSkip guard nothing is read back per step."""
    from torchrl_drs.objectives import NonFiniteSkip, discriminator_step

    disc, buffers = StageDiscriminator(2, 1), _buffers_with_a_nan_episode()
    before = {k: v.clone() for k, v in disc.state_dict().items()}
    opt = torch.optim.Adam(disc.parameters(), fused=True)
    guard = NonFiniteSkip(("loss_discriminator",), eager=False)  # the accelerator path
    out = discriminator_step(DiscriminatorLoss(disc), opt, buffers, 8, guard=guard)
    assert out is not None  # no exception yet: the step was skipped on the device
    after = disc.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert not disc.trained.any() and not opt.state[next(disc.parameters())]["step"]
    with pytest.raises(FloatingPointError, match=r"non-finite \['loss_discriminator'\].*skipped"):
        guard.check()
    guard.check()  # reported once, then cleared


def test_a_guarded_non_finite_step_on_the_cpu_raises_before_stepping():
    """The default guard checks eagerly on the CPU: the loss raises at once, no head is trained."""
    from torchrl_drs.objectives import NonFiniteSkip, discriminator_step

    disc, buffers = StageDiscriminator(2, 1), _buffers_with_a_nan_episode()
    before = {k: v.clone() for k, v in disc.state_dict().items()}
    opt = torch.optim.Adam(disc.parameters(), fused=True)
    guard = NonFiniteSkip(("loss_discriminator",))
    with pytest.raises(FloatingPointError, match=r"non-finite \['loss_discriminator'\] \(the step"):
        discriminator_step(DiscriminatorLoss(disc), opt, buffers, 8, guard=guard)
    after = disc.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert not disc.trained.any() and not opt.state
    guard.check()  # nothing pending
