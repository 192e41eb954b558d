"""``DirectAdam.step`` vs ``torch.optim.Adam(fused=True).step``, side by side, at the library's sizes.

What is timed, in this process, on one thread, in alternating rounds (the order
flips every round, so a shared machine's drift hits both alike):

- ``step``: one optimiser step on fixed gradients, for the parameter sets the loop
  steps: the SAC agent's (actor, twin critics, entropy coefficient: one grouped
  optimiser of 3 param groups, ``algo=sac_cpu``'s 2x128 and the paper's 3x256) and
  the DrS discriminator's (K=3 heads of 32 units, one parameter per head and layer:
  12 tensors; the point task's 12 observation features and pick-and-place's 47).
- ``zero_grad``: ``zero_grad(set_to_none=True)`` over the SAC agent's parameters
  (gradients set again before each call, in both), torch's and ``DirectAdam``'s.
- ``safe tanh``: the actor's squashing, forward and backward on ``[256, 3]``:
  torchrl's ``safetanh_noeps`` against ``DirectSACLoss``'s ``_SafeTanh`` (the same
  kernels; torchrl's binds its arguments through ``inspect.signature`` per call).
- ``update``: a whole ``SACAgent.update`` (loss forward, backward, step, target update)
  on one batch, with the agent's optimiser (``DirectAdam``) and with torch's fused
  Adam over the same param groups, two agents from the same initial weights.

Each line gives the median over rounds of the per-round ratio ``torch / direct`` (how
many times longer torch's step takes), its quartiles, and both medians in us.
Both compute bitwise the same update (``tests/test_optim.py``). The last line is the
SAC update's ratio at ``sac_cpu``'s sizes.

Usage::

    OMP_NUM_THREADS=1 python benchmarks/bench_optimizer_step.py
    OMP_NUM_THREADS=1 python benchmarks/bench_optimizer_step.py --rounds 9 --reps 2000

This is a script, not a test: it asserts nothing about speed.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable

import torch
from _timing import OtherLoad, quartiles
from bench_sac_update import _block
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_drs.agents import SACAgent
from torchrl_drs.modules import StageDiscriminator
from torchrl_drs.optim import DirectAdam


def _with_grads(params: list[torch.nn.Parameter]) -> list[torch.nn.Parameter]:
    for p in params:
        p.grad = torch.randn_like(p)
    return params


def _optimizer_pair(groups: list[dict]) -> tuple[Callable[[], object], Callable[[], object]]:
    """torch's and DirectAdam's step on two copies of the same parameters, state created."""
    steps = []
    for cls in (torch.optim.Adam, DirectAdam):
        copies = [
            {
                **g,
                "params": _with_grads(
                    [torch.nn.Parameter(p.detach().clone()) for p in g["params"]]
                ),
            }
            for g in groups
        ]
        opt = cls(copies, lr=3e-4, fused=True)
        opt.step()  # creates the state (torch's step either way)
        steps.append(opt.step)
    return steps[0], steps[1]


def _zero_grad_pair(groups: list[dict]) -> tuple[Callable[[], object], Callable[[], object]]:
    """torch's and DirectAdam's ``zero_grad``, each after setting the same gradients again."""
    calls = []
    for cls in (torch.optim.Adam, DirectAdam):
        opt = cls([{**g, "params": list(g["params"])} for g in groups], lr=3e-4, fused=True)
        params = [p for g in opt.param_groups for p in g["params"]]
        grads = [torch.zeros_like(p) for p in params]

        def call(opt=opt, params=params, grads=grads) -> None:
            for p, g in zip(params, grads, strict=True):
                p.grad = g
            opt.zero_grad(set_to_none=True)

        calls.append(call)
    return calls[0], calls[1]


def _safe_tanh_pair() -> tuple[Callable[[], object], Callable[[], object]]:
    """torchrl's ``safetanh_noeps`` and ``_SafeTanh``, forward and backward on ``[256, 3]``."""
    from torchrl.modules.distributions.continuous import safetanh_noeps

    from torchrl_drs.agents.sac_loss import _SafeTanh

    x = torch.randn(256, 3, requires_grad=True)

    def run(fn: Callable[[torch.Tensor], torch.Tensor]) -> Callable[[], object]:
        return lambda: torch.autograd.grad(fn(x).sum(), x)

    return run(safetanh_noeps), run(_SafeTanh.apply)


def sac_groups(obs_dim: int, act_dim: int, hidden: int, depth: int) -> list[dict]:
    agent = SACAgent(obs_dim, Bounded(-1.0, 1.0, shape=(act_dim,)), hidden=hidden, depth=depth)
    return [{"params": list(g["params"])} for g in agent.optimizer.param_groups]


def disc_groups(obs_dim: int) -> list[dict]:
    return [{"params": list(StageDiscriminator(obs_dim, 3).parameters())}]


def _batch(obs_dim: int, act_dim: int, n: int) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    nxt = TensorDict(
        observation=torch.randn(n, obs_dim, generator=g),
        reward=torch.randn(n, 1, generator=g),
        done=torch.zeros(n, 1, dtype=torch.bool),
        terminated=torch.zeros(n, 1, dtype=torch.bool),
        batch_size=[n],
    )
    return TensorDict(
        observation=torch.randn(n, obs_dim, generator=g),
        action=torch.rand(n, act_dim, generator=g) * 2 - 1,
        next=nxt,
        batch_size=[n],
    )


def update_pair(obs_dim: int, act_dim: int, hidden: int, depth: int, batch_size: int):
    """``SACAgent.update`` with torch's fused Adam and with the agent's own DirectAdam."""
    spec = Bounded(-1.0, 1.0, shape=(act_dim,))
    torch.manual_seed(0)
    plain = SACAgent(obs_dim, spec, hidden=hidden, depth=depth)
    torch.manual_seed(0)
    direct = SACAgent(obs_dim, spec, hidden=hidden, depth=depth)
    plain.optimizer = torch.optim.Adam([dict(g) for g in plain.optimizer.param_groups])
    batch = _batch(obs_dim, act_dim, batch_size)
    return (lambda: plain.update(batch)), (lambda: direct.update(batch))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--reps", type=int, default=1000, help="steps per timed block")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cases = {
        "step, SAC agent 2x128 (sac_cpu; 13 tensors, 3 groups)": _optimizer_pair(
            sac_groups(12, 3, 128, 2)
        ),
        "step, SAC agent 3x256 (the paper's; 15 tensors, 3 groups)": _optimizer_pair(
            sac_groups(47, 4, 256, 3)
        ),
        "step, discriminator K=3, 12 features (12 tensors)": _optimizer_pair(disc_groups(12)),
        "step, discriminator K=3, 47 features (12 tensors)": _optimizer_pair(disc_groups(47)),
        "zero_grad, SAC agent 2x128 (13 tensors)": _zero_grad_pair(sac_groups(12, 3, 128, 2)),
        "safe tanh forward + backward [256, 3] (torchrl's / DirectSACLoss's)": _safe_tanh_pair(),
        "update, SACAgent 2x128 batch 256 (sac_cpu)": update_pair(12, 3, 128, 2, 256),
    }
    load = OtherLoad()
    times: dict[str, tuple[list[float], list[float]]] = {name: ([], []) for name in cases}
    for r in range(args.rounds):
        for name, (torch_step, direct_step) in cases.items():
            reps = max(args.reps // 20, 20) if name.startswith("update") else args.reps
            pair = [(0, torch_step), (1, direct_step)]
            for i, fn in pair if r % 2 == 0 else pair[::-1]:
                for _ in range(reps // 10):  # warm
                    fn()
                times[name][i].append(1e6 / _block(fn, reps))  # us per call
    print(f"{args.rounds} rounds, one thread; other jobs' load: {load.cores():.2f} cores")
    for name, (t_torch, t_direct) in times.items():
        ratios = [a / b for a, b in zip(t_torch, t_direct, strict=True)]
        lo, hi = quartiles(ratios)
        print(
            f"{name}: torch {statistics.median(t_torch):.1f} us, direct "
            f"{statistics.median(t_direct):.1f} us, torch/direct = "
            f"{statistics.median(ratios):.2f} ({lo:.2f}-{hi:.2f})"
        )
    last = list(times)[-1]
    ratios = [a / b for a, b in zip(*times[last], strict=True)]
    lo, hi = quartiles(ratios)
    print(
        f"SAC update, torch's fused Adam / DirectAdam = {statistics.median(ratios):.2f} (quartiles {lo:.2f}-{hi:.2f})"
    )


if __name__ == "__main__":
    main()
