"""torchrl's ``SACLoss`` with a direct forward for plain-MLP networks: same numbers, less Python.

Why a subclass and not torchrl's forward: at the CPU configs' sizes (2x128 networks,
batch 256) torchrl's functional ``SACLoss.forward`` spends most of its time in Python,
not arithmetic: 16 ``to_module`` parameter swaps per update, the critic ensemble's
unbind of a parameter TensorDict, a ``TanhNormal`` built twice (each construction
reads three values back to the host: a device sync per read on a GPU). The direct
forward computes the same expressions, in the same order and with the same random
draws, straight from the loss's own parameter TensorDicts with ``F.linear``; the
losses and gradients are bitwise identical to torchrl's (``tests/test_sac_loss.py``).
Everything else (parameters, targets, ``SoftUpdate``, the state_dict and so the
checkpoints, the value estimator's ``gamma``) is torchrl's. Configurations the direct
path does not cover fall back to torchrl's forward (:attr:`DirectSACLoss.direct_reason`
says why). Measured: ``benchmarks/bench_sac_update.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules.distributions import TanhNormal
from torchrl.modules.distributions.continuous import safetanh_noeps
from torchrl.objectives.sac import SACLoss
from torchrl.objectives.value import TD0Estimator

__all__ = ["DirectSACLoss"]

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
_DEFAULT_TD0_KEYS = TD0Estimator._AcceptedKeys()
_LOG_2 = math.log(2.0)

#: One MLP layer: the (weight, bias) keys of a Linear in a parameter TensorDict, or an activation.
_Layer = tuple[tuple[str, ...], tuple[str, ...]] | Callable[[torch.Tensor], torch.Tensor]

#: The activations the direct path runs, as their modules' forward does (``nn.ReLU`` is
#: ``F.relu`` when not in place, ``nn.Tanh`` is ``torch.tanh``).
_ACTIVATIONS: dict[type, Callable[[torch.Tensor], torch.Tensor]] = {
    nn.ReLU: F.relu,
    nn.Tanh: torch.tanh,
}


class _SafeTanh(torch.autograd.Function):
    """torchrl's ``safetanh_noeps``, the same forward and backward, as a ``ctx``-style Function.

    torchrl's ``_SafeTanhNoEps`` defines ``setup_context``, so every ``apply`` binds its
    arguments through ``inspect.signature``: forward and backward on ``[256, 3]`` take
    196 us with it against 146 us with this (``benchmarks/bench_optimizer_step.py``; the
    direct path squashes twice an update). Without ``setup_context`` it cannot run under
    ``torch.func`` transforms, so :func:`_safe_tanh` takes torchrl's there. The kernels are the same:
    ``tanh`` clamped to ``1 - resolution``, gradient ``grad * (1 - out**2)`` (through the
    clamp, as torchrl's); tests/test_sac_loss.py checks it bitwise against torchrl's.
    """

    @staticmethod
    def forward(ctx, x: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        lim = 1.0 - torch.finfo(x.dtype).resolution
        out = x.tanh().clamp(-lim, lim)
        ctx.save_for_backward(out)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        (out,) = ctx.saved_tensors
        return grad * torch.rsub(out.pow(2), 1)


def _safe_tanh(x: torch.Tensor) -> torch.Tensor:
    """:class:`_SafeTanh`, or torchrl's ``safetanh_noeps`` under ``torch.func`` transforms."""
    if torch._C._are_functorch_transforms_active():
        return safetanh_noeps(x)
    return _SafeTanh.apply(x)


def _mlp_layers(mlp: nn.Module, prefix: tuple[str, ...]) -> list[_Layer] | str:
    """The layers of an ``nn.Sequential`` of Linear and ReLU/Tanh, or why it is not one."""
    if not isinstance(mlp, nn.Sequential):
        return f"{type(mlp).__name__} is not an nn.Sequential MLP"
    layers: list[_Layer] = []
    for name, module in mlp.named_children():
        if type(module) is nn.Linear and module.bias is not None:
            layers.append(((*prefix, name, "weight"), (*prefix, name, "bias")))
        elif type(module) in _ACTIVATIONS and not getattr(module, "inplace", False):
            layers.append(_ACTIVATIONS[type(module)])
        else:
            return f"layer {name} is {module!r} (direct path: Linear with bias, ReLU, Tanh)"
    return layers


def _run_mlp(x: torch.Tensor, weights: list) -> torch.Tensor:
    """``x`` through layers given as (weight, bias) tensor pairs and activation functions."""
    for layer in weights:
        x = F.linear(x, *layer) if isinstance(layer, tuple) else layer(x)
    return x


class DirectSACLoss(SACLoss):
    """:class:`~torchrl.objectives.SACLoss` whose forward runs plain-MLP networks directly.

    Takes exactly ``SACLoss``'s arguments. When the actor is a
    :class:`~torchrl.modules.ProbabilisticActor` over
    ``TensorDictModule(nn.Sequential(MLP, head), in_keys=["observation"],
    out_keys=["loc", "scale"])`` (MLPs of Linear layers and ReLU or Tanh, a head
    without parameters or buffers) with a :class:`TanhNormal` on ``[-1, 1]``
    (``tanh_loc=False``, default options), the critic a
    :class:`~torchrl.modules.ValueOperator` over such an MLP of
    ``["observation", "action"]``, and the loss is SAC v2 with ``loss_function="l2"``,
    a TD(0) value estimator, default keys, ``reduction="mean"``,
    ``skip_done_states=False``, no alpha bounds and a critic loop
    (``deactivate_vmap=True``), its forward gives bitwise the losses, gradients,
    ``alpha`` and ``entropy`` of ``SACLoss.forward`` (and writes the same ``td_error``
    priority), with the random draws in the same order; unlike torchrl's, it leaves no
    ``loc`` / ``scale`` entries in the input batch. Otherwise, for a batch that carries
    priority weights, a loss mask or ``steps_to_next_obs``, and for keyword inputs, it
    is ``SACLoss.forward``. :attr:`direct_reason` is ``None`` when the direct path is
    used, else the first condition that failed.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> from torch import nn
        >>> from torchrl.data import Bounded
        >>> from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
        >>> from torchrl.objectives.sac import SACLoss
        >>> from torchrl_drs.agents.sac import TanhLogStd
        >>> spec = Bounded(-1.0, 1.0, shape=(2,))
        >>> actor = ProbabilisticActor(
        ...     TensorDictModule(nn.Sequential(MLP(in_features=3, out_features=4, num_cells=[8]),
        ...         TanhLogStd()), in_keys=["observation"], out_keys=["loc", "scale"]),
        ...     in_keys=["loc", "scale"], spec=spec, distribution_class=TanhNormal,
        ...     distribution_kwargs={"low": spec.space.low, "high": spec.space.high, "tanh_loc": False})
        >>> critic = ValueOperator(MLP(in_features=5, out_features=1, num_cells=[8]),
        ...     in_keys=["observation", "action"])
        >>> kw = dict(actor_network=actor, qvalue_network=critic, loss_function="l2",
        ...     delay_qvalue=True, deactivate_vmap=True)
        >>> direct, stock = DirectSACLoss(**kw), SACLoss(**kw)
        >>> stock.load_state_dict(direct.state_dict())
        <All keys matched successfully>
        >>> direct.direct_reason is None
        True
        >>> batch = TensorDict(observation=torch.randn(6, 3), action=torch.rand(6, 2) * 2 - 1,
        ...     next=TensorDict(observation=torch.randn(6, 3), reward=torch.randn(6, 1),
        ...         done=torch.zeros(6, 1, dtype=torch.bool),
        ...         terminated=torch.zeros(6, 1, dtype=torch.bool), batch_size=[6]), batch_size=[6])
        >>> _ = torch.manual_seed(0); a = direct(batch.clone())
        >>> _ = torch.manual_seed(0); b = stock(batch.clone())
        >>> all(torch.equal(a[k], b[k]) for k in ("loss_actor", "loss_qvalue", "loss_alpha", "entropy"))
        True
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.__dict__["_actor_head"] = None
        self._actor_layers: list[_Layer] = []
        self._critic_layers: list[_Layer] = []
        self._static_reason = self._direct_setup()

    @property
    def direct_reason(self) -> str | None:
        """``None`` when :meth:`forward` takes the direct path, else why it is torchrl's forward.

        The networks are judged once, at construction; the options a user may still
        change (``set_keys``, ``reduction``, ``loss_function``, the value estimator...)
        are judged here, at every forward.
        """
        if self._static_reason is not None:
            return self._static_reason
        if self.loss_function != "l2":
            return f"loss_function={self.loss_function!r} (direct path: 'l2')"
        if self.reduction != "mean":
            return f"reduction={self.reduction!r} (direct path: 'mean')"
        if self.skip_done_states:
            return "skip_done_states=True"
        if not getattr(self, "deactivate_vmap", False):
            return "the critics run under vmap (direct path: deactivate_vmap=True)"
        if self.min_log_alpha is not None or self.max_log_alpha is not None:
            return "a clamped alpha (min_alpha/max_alpha)"
        if self.tensor_keys != self._AcceptedKeys():
            return f"non-default tensor keys {self.tensor_keys}"
        estimator = self.value_estimator  # torchrl builds its default (TD0) on first use
        if type(estimator) is not TD0Estimator or estimator.average_rewards:
            return f"value estimator {type(estimator).__name__} (direct path: TD0, no reward averaging)"
        if estimator.tensor_keys != _DEFAULT_TD0_KEYS:
            return f"value estimator keys {estimator.tensor_keys}"
        return None

    def _direct_setup(self) -> str | None:
        """Checks the networks for the direct path; the first condition that fails, or None."""
        if self._version != 2:
            return "SAC v1 (a value network)"
        actor = self.actor_network
        if len(actor.module) != 2 or not isinstance(actor.module[0], TensorDictModule):
            return "the actor is not ProbabilisticActor(TensorDictModule, distribution)"
        params_module, dist_module = actor.module
        if list(params_module.in_keys) != ["observation"] or list(params_module.out_keys) != [
            "loc",
            "scale",
        ]:
            return "the actor's network does not map observation -> (loc, scale)"
        if dist_module.distribution_class is not TanhNormal:
            return f"actor distribution {dist_module.distribution_class.__name__} (direct path: TanhNormal)"
        dist_kwargs = dict(dist_module.distribution_kwargs)
        low, high = dist_kwargs.pop("low", -1.0), dist_kwargs.pop("high", 1.0)
        if dist_kwargs.pop("tanh_loc", False) or dist_kwargs:
            return f"TanhNormal options {dist_module.distribution_kwargs} (direct path: low, high, tanh_loc=False)"
        if not (
            torch.all(torch.as_tensor(low) == -1.0) and torch.all(torch.as_tensor(high) == 1.0)
        ):
            return "action bounds other than [-1, 1]"
        net = params_module.module
        if (
            not isinstance(net, nn.Sequential)
            or len(net) != 2
            or list(net[1].parameters())
            or list(net[1].buffers())
        ):
            return "the actor's network is not nn.Sequential(MLP, a head without parameters or buffers)"
        actor_layers = _mlp_layers(net[0], ("module", "0", "module", "0"))
        if isinstance(actor_layers, str):
            return f"actor MLP: {actor_layers}"
        if getattr(net[0], "_reshape_out", False):
            return "the actor MLP reshapes its output"
        critic = self.qvalue_network
        if list(critic.in_keys) != ["observation", "action"] or list(critic.out_keys) != [
            "state_action_value"
        ]:
            return "the critic does not map (observation, action) -> state_action_value"
        critic_layers = _mlp_layers(critic.module, ("module",))
        if isinstance(critic_layers, str):
            return f"critic MLP: {critic_layers}"
        if getattr(critic.module, "_reshape_out", False):
            return "the critic MLP reshapes its output"
        for params, layers in (
            (self.actor_network_params, actor_layers),
            (self.qvalue_network_params, critic_layers),
        ):
            held = set(params.keys(True, True))
            missing = [
                k for layer in layers if isinstance(layer, tuple) for k in layer if k not in held
            ]
            if missing:  # a layout this class does not know: torchrl's forward is right for it
                return f"parameters {missing} not in the loss's parameter TensorDict"
        # not a submodule of the loss (its state_dict stays torchrl's), as torchrl keeps its networks
        self.__dict__["_actor_head"] = net[1]
        self._actor_layers, self._critic_layers = actor_layers, critic_layers
        return None

    @staticmethod
    def _weights(params: TensorDictBase, layers: list[_Layer]) -> list:
        """The layers with their (weight, bias) keys replaced by the tensors ``params`` holds."""
        return [
            (params.get(layer[0]), params.get(layer[1])) if isinstance(layer, tuple) else layer
            for layer in layers
        ]

    def _cached(self, params: TensorDictBase, layers: list[_Layer], split: bool) -> list:
        """:meth:`_weights` of ``params`` (``split``: one layer list per critic), looked up once.

        Reading six leaves of a ``TensorDictParams`` costs ~22 us, and the direct forward
        reads parameters five times an update (the actor's twice, three critic sets);
        the leaves are the same tensors from one update to the next (optimisers and
        target updates write them in place). The lookups are kept as torchrl keeps
        ``_cached_detached_qvalue_params``: under a ``_cache`` name, which
        ``LossModule._apply`` (``.to()``, ``.double()``...) erases. Per-critic slices
        are kept only for parameters without gradients (the targets, the detached
        critics): a slice of a trained parameter is taken anew in each update's graph.
        """
        cache = self.__dict__.setdefault("_cache_direct_weights", {})
        hit = cache.get((id(params), split))
        if hit is None or hit[0] is not params:  # not seen, or a new TensorDict at an old id
            hit = cache[(id(params), split)] = [params, self._weights(params, layers), None]
        if not split:
            return hit[1]
        if any(w.requires_grad for layer in hit[1] if isinstance(layer, tuple) for w in layer):
            return self._split(hit[1])  # trained: sliced in this update's graph
        if hit[2] is None:
            hit[2] = self._split(hit[1])
        return hit[2]

    def _split(self, weights: list) -> list[list]:
        """One layer list per critic: slice ``i`` of each stacked parameter."""
        return [
            [(lyr[0][i], lyr[1][i]) if isinstance(lyr, tuple) else lyr for lyr in weights]
            for i in range(self.num_qvalue_nets)
        ]

    def _critics(
        self, params: TensorDictBase, obs: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """Every critic's Q(obs, action), stacked: ``[num_qvalue_nets, *batch, 1]``."""
        x = torch.cat([obs, action], -1)  # as torchrl's MLP does with two inputs
        per_critic = self._cached(params, self._critic_layers, split=True)
        return torch.stack([_run_mlp(x, layers) for layers in per_critic])

    def _rsample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """An action and its log-probability, as ``TanhNormal.rsample_and_log_prob`` computes them."""
        loc, scale = self._actor_head(
            _run_mlp(obs, self._cached(self.actor_network_params, self._actor_layers, split=False))
        )
        # torch.distributions.Normal.rsample: loc + eps * scale, eps from normal_()
        eps = torch.empty(loc.shape, dtype=loc.dtype, device=loc.device).normal_()
        preimage = loc + eps * scale
        action = _safe_tanh(preimage)  # torchrl's SafeTanhTransform (safetanh_noeps)
        # Independent(Normal).log_prob(preimage) - TanhTransform.log_abs_det_jacobian, summed
        # the same kernels as torch's and torchrl's expressions; written as methods because
        # Tensor.__pow__ / __rsub__ are Python wrappers (~1 us each, ten calls an update)
        log_prob = (
            (preimage - loc).pow(2).neg() / scale.pow(2).mul(2) - scale.log() - _LOG_SQRT_2PI
        ).sum(-1)
        log_det = (torch.rsub(preimage, _LOG_2) - F.softplus(preimage.mul(-2.0))).mul(2.0)
        return action, log_prob - log_det.sum(-1)

    def forward(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        """SAC v2 losses; see the class docstring for when this is torchrl's forward."""
        if tensordict is None:  # keyword inputs: torchrl's dispatch handles them
            return super().forward(**kwargs)
        if (
            self.direct_reason is not None
            or self._maybe_get_priority_weight(tensordict) is not None
            or "steps_to_next_obs" in tensordict.keys()
            # torchrl's reduction masks the losses with these when present
            or any(key in tensordict.keys(True) for key in self._loss_mask_keys())
        ):
            return super().forward(tensordict)
        obs, action = tensordict.get("observation"), tensordict.get("action")
        nxt = tensordict.get("next")
        alpha = self._alpha
        # critic loss (torchrl: qvalue_v2_loss, _compute_target_v2, TD0 value_estimate)
        with torch.no_grad():
            next_action, next_log_prob = self._rsample(nxt.get("observation"))
            next_q = self._critics(
                self.target_qvalue_network_params, nxt.get("observation"), next_action
            )
            next_value = (next_q - alpha * next_log_prob.unsqueeze(-1)).min(0)[0]
            gamma = self.value_estimator.gamma
            # TD0Estimator: terminated, or done when the batch has no terminated entry
            not_terminated = (~nxt.get("terminated", nxt.get("done"))).int()
            target = (nxt.get("reward") + gamma * not_terminated * next_value).squeeze(-1)
        pred = self._critics(self.qvalue_network_params, obs, action).squeeze(-1)
        loss_qvalue = F.mse_loss(pred, target.expand_as(pred), reduction="none").sum(0).mean()
        tensordict.set(self.tensor_keys.priority, abs(pred - target).detach().max(0)[0])
        # actor loss (torchrl: actor_loss), against the critics' detached parameters
        new_action, log_prob = self._rsample(obs)
        q = self._critics(self._cached_detached_qvalue_params, obs, new_action)
        loss_actor = (alpha * log_prob - q.min(0)[0].squeeze(-1)).mean()
        log_prob = log_prob.detach()
        loss_alpha = (-self.log_alpha * (log_prob + self.target_entropy)).mean()
        return TensorDict(
            {
                "loss_actor": loss_actor,
                "loss_qvalue": loss_qvalue,
                "loss_alpha": loss_alpha,
                "alpha": alpha,
                "entropy": (-log_prob).mean(),
            },
            batch_size=[],
        )
