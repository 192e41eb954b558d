"""Adam with a direct fused step: the optimiser of the SAC agent and the discriminator.

``torch.optim.Adam(fused=True)`` spends most of a small network's step in Python
around its one fused kernel: the step wrapper (profiler record, hook loops), the
per-group ``_init_group`` pass and the functional ``adam`` dispatch with its
device/dtype grouping. At the CPU configs' sizes that is 53-97 us of a 118-221 us
step (measured: ``benchmarks/bench_optimizer_step.py``), and the loop steps an
optimiser twice per SAC update (agent, discriminator). :class:`DirectAdam` keeps
torch's optimiser (its state, state dicts, param groups and options, and the fused
kernel) and, once every parameter with a gradient has its state, calls the kernel
directly. torch has no public way to skip that bookkeeping, hence this class.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import torch
from torch.optim.optimizer import (
    Optimizer,
    _global_optimizer_post_hooks,
    _global_optimizer_pre_hooks,
)

__all__ = ["DirectAdam"]

# the options under which the direct step computes what torch's fused step computes
_DIRECT_OPTIONS = {
    "fused": True,
    "amsgrad": False,
    "capturable": False,
    "differentiable": False,
    "decoupled_weight_decay": False,
}


@functools.cache
def _adam_step() -> Callable:
    """``torch.optim.Adam.step`` with the profiler/hook wrapper every optimiser step gets.

    torch wraps a class's ``step`` once, when its first instance is built
    (``Optimizer._patch_step_function``); the wrapper is built here (once) from the
    unwrapped function so that hooks run exactly once whether or not a plain Adam
    exists yet.
    """
    step = torch.optim.Adam.step
    if getattr(step, "hooked", False):
        step = step.__wrapped__
    return Optimizer.profile_hook_step(step)


class DirectAdam(torch.optim.Adam):
    """``torch.optim.Adam(fused=True)`` whose step calls the fused kernel directly.

    The same update as torch's fused Adam, bitwise (the same kernel on the same
    tensors: ``tests/test_optim.py``), with the same state, ``state_dict`` layout and
    param-group options, so checkpoints of either load into the other. What it skips
    is the Python around the kernel, 53-97 us a step at the CPU configs' sizes
    (module docstring). ``fused`` defaults to ``True``.

    The direct path is taken when nothing depends on that Python: no closure, no step
    hooks (the optimiser's or global ones), no profiler running, every param group
    with ``fused=True`` and neither ``amsgrad``, ``capturable``, ``differentiable``,
    ``decoupled_weight_decay`` nor tensor ``lr`` / ``betas``, and every parameter that
    has a gradient already has its state (so the first step, which creates it, is
    always torch's). Anything else goes through ``torch.optim.Adam.step`` unchanged.
    As in torch, parameters without a gradient are left alone (no step, no moment
    update), and a ``found_inf`` / ``grad_scale`` set on the optimiser (what
    ``torch.amp.GradScaler`` and :class:`~torchrl_drs.objectives.NonFiniteSkip` set)
    is passed to the kernel, which then skips the step on the device.

    Args:
        params: the parameters or param groups, as for ``torch.optim.Adam``.
        lr (float): learning rate. Defaults to ``1e-3``.
        **kwargs: ``torch.optim.Adam``'s other options (``fused`` defaults to ``True``).

    Examples:
        >>> import torch
        >>> w = torch.nn.Parameter(torch.ones(3))
        >>> opt = DirectAdam([w], lr=0.1)
        >>> for _ in range(2):  # the first step is torch's (it creates the state)
        ...     opt.zero_grad()
        ...     (w * torch.tensor([1.0, -1.0, 2.0])).sum().backward()
        ...     opt.step()
        >>> w.detach()
        tensor([0.8000, 1.2000, 0.8000])
        >>> opt.state[w]["step"]
        tensor(2.)
    """

    def __init__(self, params, lr: float = 1e-3, **kwargs) -> None:
        kwargs.setdefault("fused", True)
        super().__init__(params, lr=lr, **kwargs)

    def _direct_ok(self) -> bool:
        if (
            self._optimizer_step_pre_hooks
            or self._optimizer_step_post_hooks
            or _global_optimizer_pre_hooks
            or _global_optimizer_post_hooks
            or torch._C._autograd._profiler_enabled()
        ):
            return False
        for group in self.param_groups:
            if any(group.get(k) != v for k, v in _DIRECT_OPTIONS.items()):
                return False
            if isinstance(group["lr"], torch.Tensor) or any(
                isinstance(b, torch.Tensor) for b in group["betas"]
            ):
                return False
        return True

    def step(self, closure: Callable[[], float] | None = None) -> float | None:
        """One Adam step: directly through the fused kernel when it can (see the class), else torch's.

        Args:
            closure (callable, optional): re-evaluates the loss; torch's step then runs.

        Returns:
            the closure's loss, or ``None``.
        """
        if closure is not None or not self._direct_ok():
            return _adam_step()(self, closure)
        # the lists torch's _init_group builds, for the parameters that have a gradient
        groups = []
        for group in self.param_groups:
            params = [p for p in group["params"] if p.grad is not None]
            if not params:
                continue
            states = [self.state.get(p) for p in params]
            first = params[0]
            if any(
                not s or p.grad.is_sparse or p.device != first.device or p.dtype != first.dtype
                for p, s in zip(params, states, strict=True)
            ):
                return _adam_step()(self, closure)  # a first step (state to create), or mixed
            groups.append((group, params, states))
        grad_scale = getattr(self, "grad_scale", None)
        found_inf = getattr(self, "found_inf", None)
        with torch.no_grad():
            for group, params, states in groups:
                device = params[0].device
                steps = [s["step"] for s in states]
                # what torch.optim.adam._fused_adam does for one device and dtype
                scale = None if grad_scale is None else grad_scale.to(device, non_blocking=True)
                inf = None if found_inf is None else found_inf.to(device, non_blocking=True)
                torch._foreach_add_(steps, 1)
                beta1, beta2 = group["betas"]
                torch._fused_adam_(
                    params,
                    [p.grad for p in params],
                    [s["exp_avg"] for s in states],
                    [s["exp_avg_sq"] for s in states],
                    [],
                    steps,
                    amsgrad=False,
                    lr=group["lr"],
                    beta1=beta1,
                    beta2=beta2,
                    weight_decay=group["weight_decay"],
                    eps=group["eps"],
                    maximize=group["maximize"],
                    grad_scale=scale,
                    found_inf=inf,
                )
                if inf is not None:
                    torch._foreach_sub_(steps, [inf] * len(steps))
        return None

    def zero_grad(self, set_to_none: bool = True) -> None:
        """Sets the gradients to ``None`` directly; torch's ``zero_grad`` for zeroing or under the profiler.

        torch's ``zero_grad(set_to_none=True)`` does the same loop inside a profiler
        ``record_function`` and a dynamo guard: over the SAC agent's 13 tensors 21.4 us
        against 6.0 us (``benchmarks/bench_optimizer_step.py``, gradients set again
        before each call). Under ``torch.compile`` tracing it is torch's (which dynamo skips).

        Examples:
            >>> import torch
            >>> w = torch.nn.Parameter(torch.ones(2))
            >>> opt = DirectAdam([w])
            >>> w.sum().backward()
            >>> opt.zero_grad()
            >>> w.grad is None
            True
        """
        if (
            not set_to_none
            or torch._C._autograd._profiler_enabled()
            or torch.compiler.is_compiling()
        ):
            return super().zero_grad(set_to_none)
        for group in self.param_groups:
            for p in group["params"]:
                p.grad = None


# Optimizer.__init__ wraps a class's step with the profiler/hook wrapper unless it is
# marked hooked; DirectAdam.step runs torch's wrapped step itself whenever hooks or
# the profiler are active, so the wrapper is only skipped where it has nothing to do.
DirectAdam.step.hooked = True  # type: ignore[attr-defined]
