"""DirectSACLoss: bitwise torchrl's SACLoss (losses, gradients, whole training runs), or its fallback."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives.sac import SACLoss

import torchrl_drs.agents.sac
from torchrl_drs.agents import DirectSACLoss, SACAgent


def _batch(n: int, obs_dim: int, act_dim: int, seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        observation=torch.randn(n, obs_dim, generator=g),
        action=torch.rand(n, act_dim, generator=g) * 2 - 1,
        next=TensorDict(
            observation=torch.randn(n, obs_dim, generator=g),
            reward=torch.randn(n, 1, generator=g),
            done=torch.zeros(n, 1, dtype=torch.bool),
            terminated=torch.rand(n, 1, generator=g) < 0.2,
            batch_size=[n],
        ),
        batch_size=[n],
    )


def _agents(monkeypatch, seed: int, *args, **kwargs) -> tuple[SACAgent, SACAgent]:
    """Two agents built alike from the same seed: ours, and one whose loss is torchrl's ``SACLoss``."""
    torch.manual_seed(seed)
    ours = SACAgent(*args, **kwargs)
    with monkeypatch.context() as m:
        m.setattr(torchrl_drs.agents.sac, "DirectSACLoss", SACLoss)
        torch.manual_seed(seed)
        stock = SACAgent(*args, **kwargs)
    assert type(stock.loss) is SACLoss
    for (name, p), q in zip(
        ours.loss.state_dict().items(), stock.loss.state_dict().values(), strict=True
    ):
        assert torch.equal(p, q), name
    return ours, stock


@pytest.mark.parametrize(("depth", "obs_dim", "act_dim"), [(1, 3, 1), (2, 12, 4), (3, 7, 2)])
def test_losses_and_gradients_are_torchrls_bitwise(monkeypatch, depth, obs_dim, act_dim):
    spec = Bounded(-1.0, 1.0, shape=(act_dim,))
    agent, twin = _agents(monkeypatch, depth, obs_dim, spec, hidden=32, depth=depth)
    assert isinstance(agent.loss, DirectSACLoss) and agent.loss.direct_reason is None
    stock = twin.loss
    for seed in range(3):
        batch = _batch(64, obs_dim, act_dim, seed)
        outs, grads = [], []
        for loss in (agent.loss, stock):
            loss.zero_grad(set_to_none=True)
            torch.manual_seed(100 + seed)
            td = batch.clone()
            out = loss(td)
            (out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]).backward()
            outs.append((out.detach(), td.get("td_error")))
            grads.append({k: p.grad for k, p in loss.named_parameters()})
        (a, a_err), (b, b_err) = outs
        for key in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"):
            assert torch.equal(a[key], b[key]), (key, a[key], b[key])
        assert torch.equal(a_err, b_err)
        assert grads[0].keys() == grads[1].keys()
        for name, g in grads[0].items():
            other = grads[1][name]
            assert (g is None) == (other is None), name
            assert g is None or torch.equal(g, other), name


@pytest.mark.parametrize("autocast", [None, "bf16"])
def test_a_training_run_is_torchrls_bitwise(monkeypatch, autocast):
    """500 updates (optimiser steps, target updates) of both losses end at the same parameters."""
    spec = Bounded(-1.0, 1.0, shape=(2,))
    kw = dict(hidden=32, depth=2, gamma=0.9, autocast=autocast)
    agent, twin = _agents(monkeypatch, 0, 6, spec, **kw)
    for step in range(500):
        batch = _batch(32, 6, 2, step)
        for a in (agent, twin):
            torch.manual_seed(step)
            a.update(batch.clone())
    for (name, p), (_, q) in zip(
        agent.loss.state_dict().items(), twin.loss.state_dict().items(), strict=True
    ):
        assert torch.equal(p, q), name
    assert not torch.equal(
        agent.loss.state_dict()["log_alpha"], torch.zeros(())
    )  # it trained: alpha moved from its initial 1.0


def test_other_configurations_fall_back_to_torchrls_forward(monkeypatch):
    torch.manual_seed(0)
    agent = SACAgent(4, Bounded(-2.0, 2.0, shape=(2,)), hidden=16, depth=1)
    assert agent.loss.direct_reason == "action bounds other than [-1, 1]"
    kwargs = dict(actor_network=agent.actor, qvalue_network=agent.qvalue, deactivate_vmap=True)
    smooth = DirectSACLoss(**kwargs)  # torchrl's default loss_function is smooth_l1
    assert smooth.direct_reason == "loss_function='smooth_l1' (direct path: 'l2')"
    vmapped = DirectSACLoss(**{**kwargs, "deactivate_vmap": False}, loss_function="l2")
    assert "vmap" in vmapped.direct_reason
    stock = SACLoss(**kwargs)
    stock.load_state_dict(smooth.state_dict())
    batch = _batch(16, 4, 2, 0)
    torch.manual_seed(0)
    a = smooth(batch.clone())
    torch.manual_seed(0)
    b = stock(batch.clone())
    assert torch.equal(a["loss_qvalue"], b["loss_qvalue"])
    # a batch with priority weights takes torchrl's forward too (it weighs the losses)
    ours, twin = _agents(monkeypatch, 0, 4, Bounded(-1.0, 1.0, shape=(2,)), hidden=16, depth=1)
    weighted = _batch(16, 4, 2, 0)
    weighted.set("priority_weight", torch.linspace(0.1, 2.0, 16))
    results = []
    for loss, td in (
        (ours.loss, weighted),
        (twin.loss, weighted),
        (ours.loss, _batch(16, 4, 2, 0)),
    ):
        torch.manual_seed(0)
        results.append(loss(td.clone())["loss_qvalue"])
    assert torch.equal(results[0], results[1])
    assert not torch.equal(results[0], results[2])
