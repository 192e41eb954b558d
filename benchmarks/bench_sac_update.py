"""SAC update throughput: our ``SACAgent.update`` vs a hand-written PyTorch SAC, side by side.

What is timed (one "update" = one sample + one full SAC step):

- ``ours``: ``batch = rb.sample()`` from a torchrl ``ReplayBuffer`` over a
  ``LazyTensorStorage`` filled with random PickCube-like transitions (obs 44,
  action 4), then ``torchrl_drs.agents.SACAgent.update(batch)`` (torchrl SACLoss
  with a vmapped twin critic, one backward, three Adams, SoftUpdate of the targets).
- ``plain``: a CleanRL-style update written in this file: ``torch.randint`` indices
  into plain tensors of the same size, critic step, actor step, entropy step,
  polyak update. Same sizes: 3x256 ReLU MLPs, tanh-Gaussian actor with log-std
  squashed into [-5, 2], twin critics + targets (tau 0.005), auto entropy with
  target -|A|, Adam 3e-4, gamma 0.8. One CleanRL trait is kept on purpose: the
  actor loss backpropagates into the critics' weights too (gradients that are then
  zeroed); torchrl's SACLoss detaches the critic parameters there.

Every variant gets its own networks (same seed), is warmed up (compiled variants
are compiled first; their compile time is printed), then all variants run blocks
of ``--updates`` updates in turn, ``--rounds`` times, the order rotating every
round (A B, B A, ...) so that drift of this noisy machine hits all alike.

How to read the numbers: ``upd/s`` is the median over rounds of the block
throughput, with its quartiles; ``x ours`` / ``x plain`` are medians of the
per-round ratios (the variant's throughput over that of ``ours`` / ``plain`` in
the same round), which cancels most of the drift; > 1 means faster. The headline
is ``ours / plain`` (goal >= 1.0).

Levers (``--levers``) are extra rows named ``BASE+MOD+MOD...``, BASE ``ours`` or
``plain``, each MOD one change:

- ``compile`` / ``compile-ro``: ``torch.compile`` of the whole update (sampling
  excluded), mode ``default`` / ``reduce-overhead`` (whose CUDA graphs do nothing on CPU);
- ``compile-loss`` (ours): only ``agent.loss.compile()`` (the loss forward and its
  backward; optimizers and target update stay eager);
- ``fused``: every Adam with ``fused=True`` (on CPU, torch's default Adam is the
  per-parameter for-loop, neither foreach nor fused);
- ``stock`` (ours): the agent built with torchrl's own ``SACLoss`` (its functional
  forward) instead of ``DirectSACLoss`` (bitwise the same losses; what ``SACAgent`` used
  before it); shows what the direct forward buys;
- ``bf16``: the update under ``torch.autocast(<device type>, dtype=torch.bfloat16)`` (speed only:
  whether bf16 learns as well is not checked here).

``--levers all`` runs every lever alone (``ours`` already loops its critics and uses
fused Adam: the former ``novmap`` / ``fused`` levers of ``ours`` are its defaults now). Each row's compile time is printed when it is built; a
row also says WARNING if its parameters or targets did not move (a silently broken
compiled update) or its losses are not finite.

A component table (always printed) times the sampling alone: ``rb.sample()`` vs
``torch.randint`` indexing.

``--device cuda`` builds every variant, its replay storage and its data on the GPU
(the paper's sizes are the defaults: batch 1024, 3x256); every timed block then starts
and ends with ``torch.cuda.synchronize()``, so the timers read finished GPU work, and
``bf16`` autocasts on ``cuda``. ``scripts/gpu_check.sh`` runs it; this project has not
yet run it on a GPU.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_sac_update.py                 # ours vs plain, ~1 min
    python benchmarks/bench_sac_update.py --device cuda                     # the same on the GPU
    OMP_NUM_THREADS=1 python benchmarks/bench_sac_update.py --levers all    # + every lever, ~10 min
    OMP_NUM_THREADS=1 python benchmarks/bench_sac_update.py --levers ours+stock,plain+fused

This is a script, not a test: it asserts nothing about speed.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import gc
import math
import statistics
import time
from collections.abc import Callable

import torch
import torch.nn.functional as F
from _timing import OtherLoad, machine_line, quartiles
from torch import nn

OBS_DIM, ACT_DIM = 44, 4  # PickCube-v1 state obs with the 2 stage indicators appended; 4-dim action

#: Modifiers a variant may add to its base ("ours" or "plain"), joined by "+".
MODIFIERS = {
    "compile": "torch.compile of the update, mode default",
    "compile-ro": "torch.compile of the update, mode reduce-overhead",
    "compile-loss": "ours only: agent.loss.compile() (loss forward + backward; optimizers eager)",
    "fused": "Adam(fused=True) for every optimizer",
    "stock": "ours only: torchrl's own SACLoss forward instead of DirectSACLoss",
    "bf16": "the update under torch.autocast(<device type>, dtype=torch.bfloat16)",
}
#: What --levers all runs: each lever alone, then the promising combinations.
LEVERS = (
    "ours+compile",
    "ours+compile-ro",
    "ours+compile-loss",
    "ours+stock",
    "ours+bf16",
    "plain+compile",
    "plain+compile-ro",
    "plain+fused",
    "plain+bf16",
)


def parse_variant(name: str) -> tuple[str, set[str]]:
    base, *mods = name.split("+")
    if base not in ("ours", "plain"):
        raise ValueError(f"variant {name!r}: base must be 'ours' or 'plain'")
    bad = [m for m in mods if m not in MODIFIERS]
    if bad:
        raise ValueError(
            f"variant {name!r}: unknown modifiers {bad}; choose from {list(MODIFIERS)}"
        )
    if base == "plain" and {"stock", "compile-loss"} & set(mods):
        raise ValueError(f"variant {name!r}: stock / compile-loss apply to ours only")
    if len({"compile", "compile-ro", "compile-loss"} & set(mods)) > 1:
        raise ValueError(f"variant {name!r}: pick one compile modifier")
    return base, set(mods)


# --------------------------------------------------------------------------- data
def random_transitions(n: int, seed: int, device: str = "cpu") -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)  # drawn on the CPU: the same data on every device
    data = {
        "obs": torch.randn(n, OBS_DIM, generator=g),
        "action": torch.rand(n, ACT_DIM, generator=g) * 2 - 1,
        "reward": torch.randn(n, 1, generator=g),
        "next_obs": torch.randn(n, OBS_DIM, generator=g),
        "terminated": torch.rand(n, 1, generator=g) < 0.01,
    }
    return {k: v.to(device) for k, v in data.items()}


def make_torchrl_buffer(data: dict[str, torch.Tensor], batch_size: int):
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    n = data["obs"].shape[0]
    device = data[
        "obs"
    ].device  # the storage lives where the data does (the GPU with --device cuda)
    rb = ReplayBuffer(storage=LazyTensorStorage(n, device=device), batch_size=batch_size)
    rb.extend(
        TensorDict(
            observation=data["obs"],
            action=data["action"],
            next=TensorDict(
                observation=data["next_obs"],
                reward=data["reward"],
                done=data["terminated"].clone(),
                terminated=data["terminated"].clone(),
                truncated=torch.zeros_like(data["terminated"]),
                batch_size=[n],
            ),
            batch_size=[n],
        )
    )
    return rb


# ------------------------------------------------------------------ plain SAC
def _mlp(inp: int, out: int, hidden: int, depth: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    d = inp
    for _ in range(depth):
        layers += [nn.Linear(d, hidden), nn.ReLU()]
        d = hidden
    layers.append(nn.Linear(d, out))
    return nn.Sequential(*layers)


class PlainActor(nn.Module):
    """CleanRL's tanh-Gaussian actor (action bounds [-1, 1], so no rescaling)."""

    def __init__(
        self,
        hidden: int,
        depth: int,
        log_std_min: float,
        log_std_max: float,
        obs_dim: int = OBS_DIM,
        act_dim: int = ACT_DIM,
    ) -> None:
        super().__init__()
        self.net = _mlp(obs_dim, 2 * act_dim, hidden, depth)
        self.log_std_min, self.log_std_max = log_std_min, log_std_max

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(obs).chunk(2, -1)
        log_std = torch.tanh(log_std)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (log_std + 1)
        std = log_std.exp()
        x = mean + std * torch.randn_like(mean)  # rsample
        y = torch.tanh(x)
        log_prob = -((x - mean) ** 2) / (2 * std**2) - log_std - 0.5 * math.log(2 * math.pi)
        log_prob = (log_prob - torch.log(1 - y.pow(2) + 1e-6)).sum(-1, keepdim=True)
        return y, log_prob


class PlainQ(nn.Module):
    def __init__(
        self, hidden: int, depth: int, obs_dim: int = OBS_DIM, act_dim: int = ACT_DIM
    ) -> None:
        super().__init__()
        self.net = _mlp(obs_dim + act_dim, 1, hidden, depth)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, act], -1))


class PlainSAC:
    """A hand-written SAC update in the CleanRL style (actor and critics updated every step)."""

    def __init__(
        self,
        args: argparse.Namespace,
        fused: bool = False,
        obs_dim: int = OBS_DIM,
        act_dim: int = ACT_DIM,
    ) -> None:
        h, d, device = args.hidden, args.depth, torch.device(args.device)
        self.actor = PlainActor(h, d, -5.0, 2.0, obs_dim, act_dim).to(device)
        q = [PlainQ(h, d, obs_dim, act_dim).to(device) for _ in range(4)]
        self.qf1, self.qf2, self.qf1_t, self.qf2_t = q
        self.qf1_t.load_state_dict(self.qf1.state_dict())
        self.qf2_t.load_state_dict(self.qf2.state_dict())
        for p in [*self.qf1_t.parameters(), *self.qf2_t.parameters()]:
            p.requires_grad_(False)
        self.q_params = [*self.qf1.parameters(), *self.qf2.parameters()]
        self.t_params = [*self.qf1_t.parameters(), *self.qf2_t.parameters()]
        self.q_opt = torch.optim.Adam(self.q_params, lr=3e-4, fused=fused)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-4, fused=fused)
        self.log_alpha = torch.zeros(1, device=device, requires_grad=True)  # alpha_init 1.0
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=3e-4, fused=fused)
        self.target_entropy = -float(act_dim)
        self.gamma, self.tau = 0.8, 0.005

    def update(
        self,
        obs: torch.Tensor,
        act: torch.Tensor,
        rew: torch.Tensor,
        next_obs: torch.Tensor,
        term: torch.Tensor,
    ) -> torch.Tensor:
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            next_a, next_logp = self.actor.sample(next_obs)
            q_next = torch.min(self.qf1_t(next_obs, next_a), self.qf2_t(next_obs, next_a))
            target = rew + (~term).float() * self.gamma * (q_next - alpha * next_logp)
        q1, q2 = self.qf1(obs, act), self.qf2(obs, act)
        qf_loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.q_opt.zero_grad(set_to_none=True)
        qf_loss.backward()
        self.q_opt.step()

        pi, logp = self.actor.sample(obs)
        min_q = torch.min(self.qf1(obs, pi), self.qf2(obs, pi))
        actor_loss = (alpha * logp - min_q).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()

        alpha_loss = (-self.log_alpha.exp() * (logp.detach() + self.target_entropy)).mean()
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()

        with torch.no_grad():
            for p, tp in zip(self.q_params, self.t_params, strict=True):
                tp.lerp_(p, self.tau)
        return qf_loss.detach() + actor_loss.detach()

    def probe(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self.actor.net[0].weight, self.t_params[0]


# ------------------------------------------------------------------ variants
def _build_ours(args: argparse.Namespace, *, stock: bool = False, fused: bool = False):
    from torchrl.data import Bounded
    from torchrl.objectives import group_optimizers

    import torchrl_drs.agents.sac as sac_mod
    from torchrl_drs.agents import SACAgent

    spec = Bounded(-1.0, 1.0, shape=(ACT_DIM,))
    kw = dict(
        hidden=args.hidden, depth=args.depth, gamma=0.8, tau=0.005, lr=3e-4, device=args.device
    )
    if stock:  # torchrl's SACLoss in place of DirectSACLoss, without touching the source
        from torchrl.objectives.sac import SACLoss

        orig = sac_mod.DirectSACLoss
        sac_mod.DirectSACLoss = SACLoss
        try:
            agent = SACAgent(OBS_DIM, spec, **kw)
        finally:
            sac_mod.DirectSACLoss = orig
    else:
        agent = SACAgent(OBS_DIM, spec, **kw)
    if fused:  # what sac.py would do with Adam(..., fused=True)
        loss = agent.loss
        agent.optimizer = group_optimizers(
            torch.optim.Adam(
                list(loss.actor_network_params.flatten_keys().values()), lr=3e-4, fused=True
            ),
            torch.optim.Adam(
                list(loss.qvalue_network_params.flatten_keys().values()), lr=3e-4, fused=True
            ),
            torch.optim.Adam([loss.log_alpha], lr=3e-4, fused=True),
        )
    return agent


def _ours_probe(agent) -> tuple[torch.Tensor, torch.Tensor]:
    params = agent.loss.actor_network_params.flatten_keys()
    targets = agent.loss.target_qvalue_network_params.flatten_keys()
    return next(iter(params.values())), next(iter(targets.values()))


def make_variant(
    name: str, args: argparse.Namespace, data: dict[str, torch.Tensor], rb
) -> tuple[Callable[[], object], Callable[[], tuple[torch.Tensor, torch.Tensor]]]:
    """Returns (step, probe): ``step()`` samples a batch and runs one update."""
    torch.manual_seed(args.seed)
    base, mods = parse_variant(name)
    amp = (
        functools.partial(torch.autocast, torch.device(args.device).type, dtype=torch.bfloat16)
        if "bf16" in mods
        else contextlib.nullcontext
    )

    def compiled(fn):
        if "compile" in mods:
            return torch.compile(fn)
        if "compile-ro" in mods:
            return torch.compile(fn, mode="reduce-overhead")
        return fn

    if base == "ours":
        agent = _build_ours(args, stock="stock" in mods, fused="fused" in mods)
        update = compiled(agent.update)
        if "compile-loss" in mods:
            agent.loss.compile()

        def step():
            batch = rb.sample()
            with amp():
                return update(batch)

        return step, functools.partial(_ours_probe, agent)

    plain = PlainSAC(args, fused="fused" in mods)
    update = compiled(plain.update)
    n, b = data["obs"].shape[0], args.batch_size
    obs, act, rew, nobs, term = (
        data["obs"],
        data["action"],
        data["reward"],
        data["next_obs"],
        data["terminated"],
    )

    device = obs.device

    def step():
        idx = torch.randint(0, n, (b,), device=device)
        with amp():
            return update(obs[idx], act[idx], rew[idx], nobs[idx], term[idx])

    return step, plain.probe


# ------------------------------------------------------------------ timing
def _sync() -> None:
    """Waits for the queued GPU work (a no-op without CUDA), so timers read finished work."""
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        torch.cuda.synchronize()


def _block(step: Callable[[], object], n: int) -> float:
    gc.collect()
    _sync()
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    _sync()
    return n / (time.perf_counter() - t0)


def _time_sampling(rb, data, batch_size: int, rounds: int, n: int = 200) -> None:
    size = data["obs"].shape[0]

    def torchrl_sample():
        rb.sample()

    device = data["obs"].device

    def plain_sample():
        idx = torch.randint(0, size, (batch_size,), device=device)
        for k in ("obs", "action", "reward", "next_obs", "terminated"):
            data[k][idx]

    fns = {"rb.sample()": torchrl_sample, "randint + index": plain_sample}
    res: dict[str, list[float]] = {k: [] for k in fns}
    for r in range(rounds):
        for key in list(fns) if r % 2 == 0 else list(fns)[::-1]:
            res[key].append(1e3 / _block(fns[key], n))
    print(f"\nsampling alone (batch {batch_size}, {n} calls x {rounds} rounds), ms per call:")
    for key, v in res.items():
        q1, q3 = quartiles(v)
        print(f"  {key:<18} {statistics.median(v):7.3f} ms  [{q1:.3f}-{q3:.3f}]")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--depth", type=int, default=3)
    parser.add_argument("--buffer-size", type=int, default=100_000, help="transitions stored")
    parser.add_argument("--updates", type=int, default=15, help="updates per timed block")
    parser.add_argument("--rounds", type=int, default=10, help="interleaved blocks per variant")
    parser.add_argument("--warmup", type=int, default=5, help="untimed updates after building")
    parser.add_argument(
        "--levers",
        default="",
        help="comma list of extra rows, each ours|plain[+modifier...] with modifiers "
        f"{', '.join(MODIFIERS)}; or 'all' = {', '.join(LEVERS)}",
    )
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads (default: torch's)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--device", default="cpu", help="cpu | cuda[:N]: where every variant builds and runs"
    )
    args = parser.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: torch sees no CUDA device here")

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    levers = list(LEVERS) if args.levers == "all" else [x for x in args.levers.split(",") if x]
    for lever in levers:
        try:
            parse_variant(lever)
        except ValueError as err:
            parser.error(str(err))
    names = ["ours", "plain", *levers]

    print(
        f"{machine_line()}, device {device}"
        + (f" ({torch.cuda.get_device_name(device)})" if device.type == "cuda" else "")
    )
    print(
        f"sizes: obs {OBS_DIM}, action {ACT_DIM}, MLPs {args.depth}x{args.hidden} ReLU, "
        f"batch {args.batch_size}, buffer {args.buffer_size}; {args.rounds} rounds x "
        f"{args.updates} updates per variant, order rotating per round"
    )
    data = random_transitions(args.buffer_size, args.seed, args.device)
    rb = make_torchrl_buffer(data, args.batch_size)

    steps: dict[str, Callable[[], object]] = {}
    for name in names:
        t0 = time.perf_counter()
        try:
            step, probe = make_variant(name, args, data, rb)
            before = [p.detach().clone() for p in probe()]
            for _ in range(args.warmup):
                out = step()
            after = probe()
        except Exception as err:  # a lever that does not work here is reported, not fatal
            print(f"  {name}: FAILED to build/warm up: {type(err).__name__}: {str(err)[:300]}")
            continue
        changed = all(not torch.equal(b, a.detach()) for b, a in zip(before, after, strict=True))
        finite = all(bool(torch.isfinite(v).all()) for v in _leaves(out))
        note = (
            ""
            if changed and finite
            else "  WARNING: "
            + ("params/targets did not change" if not changed else "non-finite output")
        )
        print(
            f"  built {name:<26} (+{args.warmup} warm-up updates) in {time.perf_counter() - t0:6.1f} s{note}"
        )
        steps[name] = step

    thr: dict[str, list[float]] = {n: [] for n in steps}
    order = list(steps)
    load = OtherLoad()
    for r in range(args.rounds):
        rot = order[r % len(order) :] + order[: r % len(order)]
        for name in rot:
            thr[name].append(_block(steps[name], args.updates))

    def ratio(name: str, ref: str) -> tuple[float, float, float] | None:
        if ref not in thr or name not in thr:
            return None
        rs = [a / b for a, b in zip(thr[name], thr[ref], strict=True)]
        return (statistics.median(rs), *quartiles(rs))

    others = load.cores()
    print(
        f"\nSAC updates/s (batch {args.batch_size}; median [quartiles] over {args.rounds} rounds; "
        f"other jobs' load while timing: {others:.2f} cores)"
    )
    print(f"  {'variant':<26} {'upd/s':>7} {'spread':>15}   {'x ours':>22}   {'x plain':>22}")
    for name in thr:
        med = statistics.median(thr[name])
        q1, q3 = quartiles(thr[name])
        cells = []
        for ref in ("ours", "plain"):
            r = ratio(name, ref)
            cells.append("-" if r is None else f"{r[0]:.3f} [{r[1]:.3f}-{r[2]:.3f}]")
        print(f"  {name:<26} {med:7.2f} [{q1:6.2f}-{q3:6.2f}]   {cells[0]:>22}   {cells[1]:>22}")
    r = ratio("ours", "plain")
    if r is not None:
        verdict = "meets" if r[0] >= 1.0 else "MISSES"
        print(
            f"  -> ours/plain = {r[0]:.3f} (quartiles {r[1]:.3f}-{r[2]:.3f}; device {args.device}, "
            f"batch {args.batch_size}, {args.depth}x{args.hidden}): {verdict} the >= 1.0 goal"
        )
    if others > 0.25:
        print(
            "  NOTE: other jobs shared the machine while timing: the absolute rates are low and "
            "noisy; the per-round ratios are what the interleaving protects"
        )
    _time_sampling(rb, data, args.batch_size, rounds=max(2, args.rounds // 2))


def _leaves(out) -> list[torch.Tensor]:
    if isinstance(out, torch.Tensor):
        return [out.float()]
    return [
        v.float()
        for v in out.values(True, True)
        if isinstance(v, torch.Tensor) and v.is_floating_point()
    ]


if __name__ == "__main__":
    main()
