"""DirectAdam: bitwise torch's fused Adam, and torch's step wherever the direct one would differ."""

from __future__ import annotations

import copy

import pytest
import torch
from torchrl.objectives import group_optimizers

from torchrl_drs.optim import DirectAdam


def _params(seed: int = 0) -> list[torch.nn.Parameter]:
    g = torch.Generator().manual_seed(seed)
    shapes = [(8, 5), (8,), (1, 8), (1,), (3, 4)]
    return [torch.nn.Parameter(torch.randn(s, generator=g)) for s in shapes]


def _grads(params, step: int, skip: set[int] = frozenset()) -> list[torch.Tensor | None]:
    g = torch.Generator().manual_seed(1000 + step)
    return [None if i in skip else torch.randn(p.shape, generator=g) for i, p in enumerate(params)]


def _run(opt_cls, groups_of, n_steps: int, skip_at=None, lr_at=None, found_inf_at=None):
    """Steps an optimiser over fixed gradients; returns the parameters and the optimiser."""
    params = _params()
    opt = opt_cls(groups_of(params), lr=3e-4, fused=True)
    for t in range(n_steps):
        skip = skip_at(t) if skip_at else set()
        for p, g in zip(params, _grads(params, t, skip), strict=True):
            p.grad = g
        if lr_at is not None and t in lr_at:
            for group in opt.param_groups:
                group["lr"] = lr_at[t]
        opt.found_inf = torch.tensor(float(t in found_inf_at)) if found_inf_at is not None else None
        opt.step()
    return params, opt


def _same(a, b) -> None:
    for p, q in zip(a, b, strict=True):
        assert torch.equal(p, q)


def _same_state(oa, ob, pa, pb) -> None:
    for p, q in zip(pa, pb, strict=True):
        sa, sb = oa.state.get(p, {}), ob.state.get(q, {})
        assert sa.keys() == sb.keys()
        for k in sa:
            assert torch.equal(sa[k], sb[k]), k


ONE_GROUP = list  # every parameter in one group


def TWO_GROUPS(params):  # noqa: N802 - a constant-like builder
    return [
        {"params": params[:2]},
        {"params": params[2:], "lr": 1e-3, "betas": (0.8, 0.99), "weight_decay": 0.01},
    ]


@pytest.mark.parametrize("groups_of", [ONE_GROUP, TWO_GROUPS], ids=["one_group", "two_groups"])
def test_bitwise_torch_fused_adam(groups_of) -> None:
    # heads 1 and 3 without a gradient in some steps (a done head, or one without data),
    # the learning rate changed mid-run (what a scheduler does)
    def skip_at(t):
        return {1} if t % 3 == 0 else ({3} if t % 5 == 0 else set())

    kw = dict(skip_at=skip_at, lr_at={20: 1e-4})
    pa, oa = _run(torch.optim.Adam, groups_of, 40, **kw)
    pb, ob = _run(DirectAdam, groups_of, 40, **kw)
    _same(pa, pb)
    _same_state(oa, ob, pa, pb)
    # and the steps did move the parameters
    assert not torch.equal(pa[0], _params()[0])


def test_found_inf_skips_the_step_as_torch_does() -> None:
    kw = dict(found_inf_at={3, 4, 9})
    pa, oa = _run(torch.optim.Adam, ONE_GROUP, 12, **kw)
    pb, ob = _run(DirectAdam, ONE_GROUP, 12, **kw)
    _same(pa, pb)
    _same_state(oa, ob, pa, pb)
    assert float(ob.state[pb[0]]["step"]) == 12 - 3


def test_direct_path_is_taken_and_torch_path_otherwise(monkeypatch) -> None:
    calls = []
    real = torch._fused_adam_

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    params = _params()
    opt = DirectAdam(params, lr=1e-3)
    for p in params:
        p.grad = torch.ones_like(p)
    opt.step()  # the first step creates the state: torch's
    import torchrl_drs.optim as optim_mod

    taken = []
    monkeypatch.setattr(optim_mod.torch, "_fused_adam_", counting)
    real_step = optim_mod._adam_step

    def torch_step():
        taken.append(1)
        return real_step()

    monkeypatch.setattr(optim_mod, "_adam_step", torch_step)
    opt.step()
    assert (len(taken), len(calls)) == (0, 1)  # direct
    handle = opt.register_step_post_hook(lambda *a: calls.append("hook"))
    opt.step()
    assert len(taken) == 1 and calls.count("hook") == 1  # torch's, the hook once
    handle.remove()
    opt.param_groups[0]["lr"] = torch.tensor(1e-3)  # a tensor lr: torch's
    opt.step()
    assert len(taken) == 2
    opt.param_groups[0]["lr"] = 1e-3
    with torch.profiler.profile():
        opt.step()
    assert len(taken) == 3  # the profiler sees torch's step and its record
    assert opt.step(closure=lambda: 1.5) == 1.5
    assert len(taken) == 4


def test_state_dicts_interchange_with_torch_adam() -> None:
    pa, oa = _run(torch.optim.Adam, TWO_GROUPS, 5)
    pb = [torch.nn.Parameter(p.detach().clone()) for p in pa]
    ob = DirectAdam(TWO_GROUPS(pb), lr=3e-4)
    ob.load_state_dict(copy.deepcopy(oa.state_dict()))
    for t in range(5, 10):  # both go on from the same state
        for p, q, g in zip(pa, pb, _grads(pa, t), strict=True):
            p.grad, q.grad = g, g.clone()
        oa.step()
        ob.step()
    _same(pa, pb)
    assert ob.state_dict()["param_groups"] == oa.state_dict()["param_groups"]


def test_group_optimizers_keeps_the_class() -> None:
    a, b = _params()[:2], _params()[2:]
    grouped = group_optimizers(DirectAdam(a, lr=1e-3), DirectAdam(b, lr=3e-4))
    assert type(grouped) is DirectAdam
    assert [g["lr"] for g in grouped.param_groups] == [1e-3, 3e-4]
    assert all(g["fused"] for g in grouped.param_groups)


def test_zero_grad_sets_none_directly_and_is_torchs_otherwise() -> None:
    params = _params()
    opt = DirectAdam(params, lr=1e-3)

    def fill() -> None:
        for i, p in enumerate(params):
            p.grad = None if i == 1 else torch.ones_like(p)  # one without a gradient

    fill()
    opt.zero_grad()
    assert all(p.grad is None for p in params)
    fill()
    opt.zero_grad(set_to_none=False)  # torch's: zeroed in place, kept
    assert params[1].grad is None
    assert all(torch.equal(p.grad, torch.zeros_like(p)) for i, p in enumerate(params) if i != 1)
    fill()
    with torch.profiler.profile() as prof:  # torch's, so the profiler sees its record
        opt.zero_grad()
    assert all(p.grad is None for p in params)
    assert any("zero_grad" in e.name for e in prof.events())
