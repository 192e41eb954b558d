"""DirectSACLoss and ForeachSoftUpdate: bitwise torchrl's SACLoss and SoftUpdate (losses, gradients, whole training runs), or the fallback."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate
from torchrl.objectives.sac import SACLoss

import torchrl_drs.agents.sac
from torchrl_drs.agents import DirectSACLoss, SACAgent
from torchrl_drs.agents.sac_loss import _safe_tanh, _SafeTanh
from torchrl_drs.agents.target_update import ForeachSoftUpdate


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
    """Two agents built alike from the same seed: ours, and torchrl's (``SACLoss``, ``SoftUpdate``)."""
    torch.manual_seed(seed)
    ours = SACAgent(*args, **kwargs)
    with monkeypatch.context() as m:
        m.setattr(torchrl_drs.agents.sac, "DirectSACLoss", SACLoss)
        m.setattr(torchrl_drs.agents.sac, "ForeachSoftUpdate", SoftUpdate)
        torch.manual_seed(seed)
        stock = SACAgent(*args, **kwargs)
    assert type(stock.loss) is SACLoss and type(stock.target_updater) is SoftUpdate
    assert type(ours.target_updater) is ForeachSoftUpdate
    for (name, p), q in zip(
        ours.loss.state_dict().items(), stock.loss.state_dict().values(), strict=True
    ):
        assert torch.equal(p, q), name
    return ours, stock


def _assert_same_step(ours: DirectSACLoss, stock: SACLoss, batch: TensorDict, seed: int) -> None:
    """One forward and backward of each loss on ``batch``: the same losses, td_error and gradients, bitwise."""
    outs, grads = [], []
    for loss in (ours, stock):
        loss.zero_grad(set_to_none=True)
        torch.manual_seed(seed)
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


@pytest.mark.parametrize(("depth", "obs_dim", "act_dim"), [(1, 3, 1), (2, 12, 4), (3, 7, 2)])
def test_losses_and_gradients_are_torchrls_bitwise(monkeypatch, depth, obs_dim, act_dim):
    spec = Bounded(-1.0, 1.0, shape=(act_dim,))
    agent, twin = _agents(monkeypatch, depth, obs_dim, spec, hidden=32, depth=depth)
    assert isinstance(agent.loss, DirectSACLoss) and agent.loss.direct_reason is None
    for seed in range(3):
        _assert_same_step(agent.loss, twin.loss, _batch(64, obs_dim, act_dim, seed), 100 + seed)


def test_kept_parameter_lookups_follow_the_parameters(monkeypatch):
    """The direct path keeps its parameter lookups across updates (``DirectSACLoss._cached``).

    They must see new values loaded in place, a ``.to()`` of the loss (which replaces
    every parameter's data) and a critic frozen then trained again (its slices must
    then carry gradients again); each case is compared bitwise with torchrl's loss.
    """
    spec = Bounded(-1.0, 1.0, shape=(2,))
    agent, twin = _agents(monkeypatch, 0, 5, spec, hidden=16, depth=2)
    other, _ = _agents(monkeypatch, 1, 5, spec, hidden=16, depth=2)
    ours, stock = agent.loss, twin.loss
    _assert_same_step(ours, stock, _batch(16, 5, 2, 0), 0)  # the lookups are kept from here
    for loss in (ours, stock):  # in place
        loss.load_state_dict(other.loss.state_dict())
    _assert_same_step(ours, stock, _batch(16, 5, 2, 1), 1)
    for loss in (ours, stock):  # the critics frozen, then every parameter's data replaced
        loss.qvalue_network_params.requires_grad_(False)
        loss.double()
    double = _batch(16, 5, 2, 2).apply(lambda x: x.double() if x.is_floating_point() else x)
    _assert_same_step(ours, stock, double, 2)  # no critic gradients on either side
    assert ours.qvalue_network_params.get(("module", "0", "weight")).dtype == torch.float64
    for loss in (ours, stock):
        loss.qvalue_network_params.requires_grad_(True)
    _assert_same_step(ours, stock, double, 3)
    assert ours.qvalue_network_params.get(("module", "0", "weight")).grad is not None


@pytest.mark.parametrize("autocast", [None, "bf16"])
def test_a_training_run_is_torchrls_bitwise(monkeypatch, autocast):
    """500 updates (optimiser steps, target updates) of both agents end at the same parameters and targets."""
    spec = Bounded(-1.0, 1.0, shape=(2,))
    kw = dict(hidden=32, depth=2, gamma=0.9, autocast=autocast)
    agent, twin = _agents(monkeypatch, 0, 6, spec, **kw)
    assert agent.loss.direct_reason is None  # else both sides would run torchrl's forward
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


def test_soft_updates_follow_a_loss_moved_with_to(monkeypatch):
    """ForeachSoftUpdate keeps its leaves (in the loss's cache); after ``.double()`` it moves the new ones, as torchrl's."""
    spec = Bounded(-1.0, 1.0, shape=(2,))
    agent, twin = _agents(monkeypatch, 0, 5, spec, hidden=16, depth=1)

    def steps(seed: int) -> None:  # the critics moved in place, then a soft update on both sides
        for a in (agent, twin):
            g = torch.Generator().manual_seed(seed)
            with torch.no_grad():
                for p in a.loss.qvalue_network_params.values(True, True):
                    p.add_(torch.randn(p.shape, generator=g).to(p.dtype))
            a.target_updater.step()

    def targets(a: SACAgent) -> dict:
        return {k: v.clone() for k, v in a.loss.state_dict().items() if "target_qvalue" in k}

    for seed in range(3):
        steps(seed)
    for a in (agent, twin):
        a.loss.double()
    before = targets(agent)
    for seed in range(3, 6):
        steps(seed)
    after, stock = targets(agent), targets(twin)
    assert all(v.dtype == torch.float64 for v in after.values())
    assert all(not torch.equal(before[k], after[k]) for k in after), "the targets did not move"
    for k in after:
        assert torch.equal(after[k], stock[k]), k


def test_other_configurations_fall_back_to_torchrls_forward():
    torch.manual_seed(0)
    wide = SACAgent(4, Bounded(-2.0, 2.0, shape=(2,)), hidden=16, depth=1)
    assert wide.loss.direct_reason == "action bounds other than [-1, 1]"
    agent = SACAgent(4, Bounded(-1.0, 1.0, shape=(2,)), hidden=16, depth=1)
    kwargs = dict(actor_network=agent.actor, qvalue_network=agent.qvalue, deactivate_vmap=True)
    smooth = DirectSACLoss(**kwargs)  # torchrl's default loss_function is smooth_l1
    assert smooth.direct_reason == "loss_function='smooth_l1' (direct path: 'l2')"
    vmapped = DirectSACLoss(**{**kwargs, "deactivate_vmap": False}, loss_function="l2")
    assert "vmap" in vmapped.direct_reason
    # options changed after construction are seen at the next forward
    changed = DirectSACLoss(**kwargs, loss_function="l2")
    assert changed.direct_reason is None
    changed.reduction = "sum"
    assert changed.direct_reason == "reduction='sum' (direct path: 'mean')"
    changed.reduction = "mean"
    changed.set_keys(terminated="done")
    assert changed.direct_reason.startswith("non-default tensor keys")


def test_the_fallback_computes_torchrls_loss():
    """A configuration outside the direct path (smooth_l1) gives torchrl's own losses, not the l2 ones."""
    torch.manual_seed(0)
    agent = SACAgent(4, Bounded(-1.0, 1.0, shape=(2,)), hidden=16, depth=1)
    kwargs = dict(actor_network=agent.actor, qvalue_network=agent.qvalue, deactivate_vmap=True)
    torch.manual_seed(1)
    ours = DirectSACLoss(**kwargs, loss_function="smooth_l1")
    torch.manual_seed(1)
    stock = SACLoss(**kwargs, loss_function="smooth_l1")
    torch.manual_seed(1)
    direct = DirectSACLoss(**kwargs, loss_function="l2")
    assert ours.direct_reason is not None and direct.direct_reason is None
    batch = _batch(64, 4, 2, 0)
    # TD errors beyond smooth_l1's quadratic zone: the two q-losses differ
    batch["next", "reward"] *= 10
    outs = []
    for loss in (ours, stock, direct):
        torch.manual_seed(7)
        outs.append(loss(batch.clone()))
    for key in ("loss_actor", "loss_qvalue", "loss_alpha"):
        assert torch.equal(outs[0][key], outs[1][key]), key
    assert not torch.equal(outs[0]["loss_qvalue"], outs[2]["loss_qvalue"])
    assert torch.equal(outs[0]["loss_actor"], outs[2]["loss_actor"])  # same draws, same actor loss


class _HeadWithBuffer(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("lo", torch.tensor(-5.0))

    def forward(self, x):
        loc, log_std = x.chunk(2, -1)
        return loc, log_std.clamp_min(self.lo).exp()


def test_a_head_with_buffers_takes_torchrls_forward_and_the_state_dict_stays_torchrls():
    from tensordict.nn import TensorDictModule
    from torchrl.modules import MLP, ProbabilisticActor, TanhNormal

    spec = Bounded(-1.0, 1.0, shape=(2,))
    net = torch.nn.Sequential(MLP(in_features=4, out_features=4, num_cells=[8]), _HeadWithBuffer())
    actor = ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high, "tanh_loc": False},
    )
    agent = SACAgent(4, spec, hidden=8, depth=1)
    kw = dict(
        actor_network=actor, qvalue_network=agent.qvalue, loss_function="l2", deactivate_vmap=True
    )
    loss = DirectSACLoss(**kw)
    assert "without parameters or buffers" in loss.direct_reason
    assert set(loss.state_dict()) == set(SACLoss(**kw).state_dict())
    ours = agent.loss  # a direct one: its state_dict is torchrl's too
    assert ours.direct_reason is None
    SACLoss(
        actor_network=agent.actor,
        qvalue_network=agent.qvalue,
        loss_function="l2",
        deactivate_vmap=True,
        delay_qvalue=True,
    ).load_state_dict(ours.state_dict())


@pytest.mark.parametrize("case", ["priority_weight", "loss_mask", "no_terminated", "keywords"])
def test_batches_torchrl_treats_specially_give_torchrls_numbers(monkeypatch, case):
    """Weighted or masked batches, a batch without ``terminated``, keyword inputs: as torchrl."""
    ours, twin = _agents(monkeypatch, 0, 4, Bounded(-1.0, 1.0, shape=(2,)), hidden=16, depth=1)
    batch = _batch(16, 4, 2, 0)
    if case == "priority_weight":
        batch.set("priority_weight", torch.linspace(0.1, 2.0, 16))
    elif case == "loss_mask":
        batch.set("shifted_valid", torch.arange(16) % 3 != 0)
    elif case == "no_terminated":
        batch.set(("next", "done"), torch.arange(16).unsqueeze(-1) % 4 == 0)
        del batch["next", "terminated"]
    results = []
    for loss, td in ((ours.loss, batch), (twin.loss, batch), (ours.loss, _batch(16, 4, 2, 0))):
        torch.manual_seed(0)
        if case == "keywords":
            flat = {k if isinstance(k, str) else "_".join(k): v for k, v in td.items(True, True)}
            out = loss(**flat)
            results.append(out[list(loss.out_keys).index("loss_qvalue")])
        else:
            results.append(loss(td.clone())["loss_qvalue"])
    assert torch.equal(results[0], results[1])
    if case != "keywords":
        assert not torch.equal(results[0], results[2])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.bfloat16])
def test_safe_tanh_is_torchrls_bitwise(dtype):
    from torchrl.modules.distributions.continuous import safetanh_noeps

    g = torch.Generator().manual_seed(0)
    # values where tanh saturates (clamped) and where it does not
    x = torch.cat([torch.randn(500, generator=g) * 3, torch.tensor([-30.0, 0.0, 9.0, 30.0])])
    x, w = x.to(dtype), torch.randn(x.shape, generator=g).to(dtype)
    ours_x, torchrl_x = x.clone().requires_grad_(), x.clone().requires_grad_()
    ours, theirs = _SafeTanh.apply(ours_x), safetanh_noeps(torchrl_x)
    assert torch.equal(ours, theirs) and bool((theirs.abs() < 1).all())
    (ours * w).sum().backward()
    (theirs * w).sum().backward()
    assert torch.equal(ours_x.grad, torchrl_x.grad)
    # under bf16 autocast (SACAgent(autocast="bf16")), twice differentiated, and under vmap
    with torch.autocast("cpu", dtype=torch.bfloat16):
        a = _safe_tanh(ours_x.detach().float().requires_grad_() * 1.5)
        b = safetanh_noeps(torchrl_x.detach().float().requires_grad_() * 1.5)
    assert a.dtype == b.dtype and torch.equal(a, b)
    xs = [x.detach().clone().requires_grad_() for _ in range(2)]
    grads = []
    for fn, xi in zip((_safe_tanh, safetanh_noeps), xs, strict=True):
        (g,) = torch.autograd.grad((fn(xi) * w).sum(), xi, create_graph=True)
        grads.append((g, *torch.autograd.grad(g.sum(), xi)))
    assert all(torch.equal(p, q) for p, q in zip(*grads, strict=True))
    assert torch.equal(torch.vmap(_safe_tanh)(x.view(4, -1)), safetanh_noeps(x).view(4, -1))
