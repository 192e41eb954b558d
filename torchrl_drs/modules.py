"""The per-stage discriminator of DrS."""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["StageDiscriminator"]

# per-head parameter lists; their stacked names in a state dict (format 1's layout)
_W1, _B1, _W2, _B2 = "w1", "b1", "w2", "b2"
_STACKED = {_W1: "weight1", _B1: "bias1", _W2: "weight2", _B2: "bias2"}
# a head as nn.Sequential(Linear, Sigmoid, Linear)
_HEAD_LAYOUT = {"0.weight": _W1, "0.bias": _B1, "2.weight": _W2, "2.bias": _B2}


def _stack_state_dict(module: nn.Module, state: dict, prefix: str, local_metadata: dict) -> None:
    """``state_dict`` post hook: per-head entries ``w1.0``, ``w1.1``, ... -> stacked ``weight1``."""
    for name, stacked in _STACKED.items():
        keys = [f"{prefix}{name}.{k}" for k in range(module.n_stages)]
        state[prefix + stacked] = torch.stack([state.pop(key) for key in keys])


def _split_state_dict(module: nn.Module, state: dict, prefix: str, *args: object) -> None:
    """``load_state_dict`` pre hook: stacked ``weight1 [K, ...]`` -> per-head entries."""
    for name, stacked in _STACKED.items():
        value = state.pop(prefix + stacked, None)
        if value is None:
            continue  # missing: load_state_dict reports the per-head keys
        if value.ndim == 0 or value.shape[0] != module.n_stages:
            raise ValueError(
                f"StageDiscriminator: state entry {prefix + stacked!r} has shape "
                f"{tuple(value.shape)}; expected {module.n_stages} heads first."
            )
        for k in range(module.n_stages):
            state[f"{prefix}{name}.{k}"] = value[k]


class StageDiscriminator(nn.Module):
    """``K`` discriminator heads ``Linear(obs_dim, hidden) -> Sigmoid -> Linear(hidden, 1)``.

    Head ``k`` scores how much a next state looks like "success for stage k"
    (it belongs to a trajectory that went beyond stage ``k``) rather than
    "failure for stage k" (docs/method.md §3). Each head has its own parameters, so an
    optimiser over ``disc.parameters()`` (``torch.optim.Adam`` included) keeps
    per-head step counts and moments, and a head left out of a step (done, or no data
    yet) gets no gradient and is not moved. The forward stacks the heads and evaluates
    all of them in one batched matrix product; state dicts store them stacked
    (``weight1: [K, hidden, obs_dim]`` ...). Each head is initialised exactly like an
    independent :class:`torch.nn.Linear` pair.

    Two bool masks of shape ``[K]`` are registered as buffers, so they are saved
    and loaded with the weights:

    - ``trained``: the head has taken at least one optimiser step (:meth:`mark_trained`);
      the DrS reward uses ``tanh(D_k)`` only for trained heads.
    - ``done``: the head has stopped training (head early stop, docs/method.md §3);
      :class:`~torchrl_drs.DiscriminatorLoss` skips it.

    Args:
        obs_dim (int): observation size (including the appended stage indicators).
        n_stages (int): the number of stages ``K`` (= number of heads).
        hidden (int): hidden width of each head. Defaults to ``32``.

    Examples:
        >>> import torch
        >>> disc = StageDiscriminator(obs_dim=5, n_stages=3)
        >>> disc.logits(torch.randn(7, 5)).shape
        torch.Size([7, 3])
        >>> disc.logits_per_head(torch.randn(3, 4, 5)).shape  # one batch per head
        torch.Size([3, 4])
        >>> disc.trained
        tensor([False, False, False])
    """

    def __init__(self, obs_dim: int, n_stages: int, hidden: int = 32) -> None:
        super().__init__()
        if obs_dim < 1 or n_stages < 1 or hidden < 1:
            raise ValueError(
                "StageDiscriminator: obs_dim, n_stages and hidden must be >= 1, got "
                f"obs_dim={obs_dim}, n_stages={n_stages}, hidden={hidden}."
            )
        self.obs_dim = obs_dim
        self.n_stages = n_stages
        self.hidden = hidden
        # One Parameter per head and layer (not one stacked [K, ...] Parameter): an
        # optimiser then keeps each head's own Adam step count and moments, and a head
        # that takes no part in a step (done, or no data yet) gets no gradient at all
        # (None, not zero), so Adam leaves it untouched. The forward stacks them.
        shapes = {_W1: (hidden, obs_dim), _B1: (hidden,), _W2: (1, hidden), _B2: (1,)}
        for name, shape in shapes.items():
            params = [nn.Parameter(torch.empty(shape)) for _ in range(n_stages)]
            self.add_module(name, nn.ParameterList(params))
        self.register_buffer("trained", torch.zeros(n_stages, dtype=torch.bool))
        self.register_buffer("done", torch.zeros(n_stages, dtype=torch.bool))
        # state dicts keep the stacked layout of format 1 (weight1: [K, hidden, obs_dim], ...)
        self.register_state_dict_post_hook(_stack_state_dict)
        self.register_load_state_dict_pre_hook(_split_state_dict)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Initialises every head like a pair of fresh ``nn.Linear`` layers."""
        with torch.no_grad():
            for w, b in ((_W1, _B1), (_W2, _B2)):
                weights, biases = getattr(self, w), getattr(self, b)
                fan_in = weights[0].shape[-1]
                for weight in weights:
                    nn.init.kaiming_uniform_(weight, a=math.sqrt(5))
                bound = 1.0 / math.sqrt(fan_in)
                # one draw for all heads' biases, in the order of the stacked layout
                # (initial weights are bit-identical to format 1's for the same seed)
                drawn = nn.init.uniform_(
                    torch.empty(self.n_stages, *biases[0].shape), -bound, bound
                )
                for k, bias in enumerate(biases):
                    bias.copy_(drawn[k])
        self.trained.zero_()
        self.done.zero_()

    def _check_obs(self, obs: torch.Tensor) -> None:
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(
                f"StageDiscriminator: observation has {obs.shape[-1]} features, the "
                f"discriminator was built for obs_dim={self.obs_dim}. Check the "
                "observation key and that the stage indicators are appended."
            )

    def stacked(
        self, grad_heads: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The heads' weights stacked: ``w1 [K, hidden, obs_dim], b1 [K, hidden], w2 [K, 1, hidden], b2 [K, 1]``.

        Args:
            grad_heads (torch.Tensor, optional): bool ``[K]``, on the CPU; heads outside
                it are detached, so a backward pass gives them no gradient. ``None``:
                every head keeps its graph.

        Examples:
            >>> import torch
            >>> disc = StageDiscriminator(3, 2, hidden=4)
            >>> [tuple(t.shape) for t in disc.stacked()]
            [(2, 4, 3), (2, 4), (2, 1, 4), (2, 1)]
        """
        keep = None if grad_heads is None else grad_heads.tolist()
        out = []
        for name in (_W1, _B1, _W2, _B2):
            params = self._head_params(name)
            if keep is not None:
                params = [p if k else p.detach() for p, k in zip(params, keep, strict=True)]
            out.append(torch.stack(params))
        return out[0], out[1], out[2], out[3]

    def _head_params(self, name: str) -> list[nn.Parameter]:
        """The K parameters of one layer entry, head 0 first.

        Read from the ``ParameterList``'s own dict: iterating a ``ParameterList``
        goes through its ``__getitem__`` per element, which cost more than the
        ``torch.stack`` of them (this is read twice per update: the sample-time reward
        and the discriminator step).
        """
        return list(self._modules[name]._parameters.values())

    @property
    def device(self) -> torch.device:
        """The device of the heads' weights."""
        return next(iter(self._modules[_W1]._parameters.values())).device

    def done_host(self) -> torch.Tensor:
        """``done`` as a CPU bool ``[K]``, copied from the device only when ``done`` changed.

        A discriminator step decides on the host which heads take part (per-head
        parameters), every step; reading ``done`` from a GPU each time would be a
        device-to-host sync per step. The copy is keyed on the buffer tensor and its
        in-place version counter, so every write (``|=``, ``fill_``,
        ``load_state_dict``, ``.to()``) is seen.

        Examples:
            >>> disc = StageDiscriminator(3, 2)
            >>> disc.done_host()
            tensor([False, False])
            >>> disc.done[1] = True
            >>> disc.done_host()
            tensor([False,  True])
        """
        src, seen = self.done, getattr(self, "_done_host_seen", None)
        if seen is None or seen[0] is not src or seen[1] != src._version:
            self._done_host = src.to("cpu", copy=True)
            self._done_host_seen = (src, src._version)  # holds src: its id is not reused
        return self._done_host

    def logits(self, obs: torch.Tensor) -> torch.Tensor:
        """Evaluates every head on the same observations.

        Args:
            obs (torch.Tensor): ``[..., obs_dim]``.

        Returns:
            The logits ``[..., K]``.

        Examples:
            >>> import torch
            >>> StageDiscriminator(3, 2).logits(torch.zeros(3)).shape
            torch.Size([2])
        """
        self._check_obs(obs)
        w1, b1, w2, b2 = self.stacked()
        lead, (k, hidden) = obs.shape[:-1], b1.shape
        obs = obs.to(w1.dtype).reshape(-1, self.obs_dim)
        # all heads' first layers as one [N, K * hidden] matmul (what einsum("...d,khd->...kh")
        # computes, without its per-call equation parsing)
        h = torch.sigmoid(torch.mm(obs, w1.reshape(k * hidden, -1).T).view(-1, k, hidden) + b1)
        return ((h * w2.squeeze(1)).sum(-1) + b2.squeeze(-1)).view(*lead, k)

    def logits_per_head(
        self,
        obs: torch.Tensor,
        grad_heads: torch.Tensor | None = None,
        *,
        weights: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Evaluates head ``k`` on its own batch ``obs[k]``.

        Args:
            obs (torch.Tensor): ``[K, N, obs_dim]``.
            grad_heads (torch.Tensor, optional): bool ``[K]`` (CPU): only these heads
                get gradients from a backward pass (see :meth:`stacked`).
            weights (tuple, optional): ``stacked(grad_heads)``, when several batches are
                evaluated with the same weights (stacked once); ``grad_heads`` is then unused.

        Returns:
            The logits ``[K, N]``.

        Examples:
            >>> import torch
            >>> StageDiscriminator(3, 2).logits_per_head(torch.zeros(2, 5, 3)).shape
            torch.Size([2, 5])
        """
        self._check_obs(obs)
        if obs.ndim != 3 or obs.shape[0] != self.n_stages:
            raise ValueError(
                f"StageDiscriminator.logits_per_head: expected [K={self.n_stages}, N, "
                f"{self.obs_dim}], got {tuple(obs.shape)}."
            )
        w1, b1, w2, b2 = self.stacked(grad_heads) if weights is None else weights
        obs = obs.to(w1.dtype)
        h = torch.sigmoid(torch.baddbmm(b1.unsqueeze(1), obs, w1.transpose(1, 2)))
        return torch.baddbmm(b2.unsqueeze(1), h, w2.transpose(1, 2)).squeeze(-1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Same as :meth:`logits`."""
        return self.logits(obs)

    def mark_all_trained(self) -> StageDiscriminator:
        """Marks every head trained and done (reward reuse: the heads are frozen).

        For a reward artifact whose heads all trained (e.g. the reference
        implementation's); :meth:`freeze` keeps the saved ``trained`` mask instead.

        Examples:
            >>> StageDiscriminator(3, 2).mark_all_trained().trained
            tensor([True, True])
        """
        self.trained.fill_(True)
        self.done.fill_(True)
        return self

    def freeze(self) -> StageDiscriminator:
        """Marks every head done and stops gradients (reward reuse); ``trained`` is kept.

        Examples:
            >>> disc = StageDiscriminator(3, 2).freeze()
            >>> disc.done, disc.trained, any(p.requires_grad for p in disc.parameters())
            (tensor([True, True]), tensor([False, False]), False)
        """
        self.done.fill_(True)
        self.requires_grad_(False)
        return self

    def mark_trained(self, heads: torch.Tensor) -> StageDiscriminator:
        """Marks ``heads`` (bool ``[K]``) trained: call it after the optimiser stepped them.

        The DrS reward uses ``tanh(D_k)`` only for trained heads. :func:`discriminator_step`
        (and the trainer) call it with the loss's ``active_heads`` after ``optimizer.step()``.

        Examples:
            >>> import torch
            >>> StageDiscriminator(3, 2).mark_trained(torch.tensor([True, False])).trained
            tensor([ True, False])
        """
        # in place, not `|=` (which re-assigns the buffer through nn.Module.__setattr__)
        self.trained.bitwise_or_(heads.to(self.trained.device, torch.bool))
        return self

    def head_state_dict(self, k: int) -> dict[str, torch.Tensor]:
        """Head ``k`` in the layout of ``nn.Sequential(Linear, Sigmoid, Linear)``.

        Examples:
            >>> sorted(StageDiscriminator(3, 2).head_state_dict(0))
            ['0.bias', '0.weight', '2.bias', '2.weight']
        """
        return {key: getattr(self, name)[k].detach().clone() for key, name in _HEAD_LAYOUT.items()}

    def load_head_state_dict(self, k: int, state: dict[str, torch.Tensor]) -> None:
        """Loads head ``k`` from the ``nn.Sequential(Linear, Sigmoid, Linear)`` layout.

        Examples:
            >>> a, b = StageDiscriminator(3, 2), StageDiscriminator(3, 2)
            >>> b.load_head_state_dict(1, a.head_state_dict(1))
            >>> bool((a.head_state_dict(1)["0.weight"] == b.head_state_dict(1)["0.weight"]).all())
            True
        """
        for key, name in _HEAD_LAYOUT.items():
            param = getattr(self, name)[k]
            if key not in state:
                raise KeyError(f"StageDiscriminator: head {k} state lacks {key!r}.")
            if tuple(state[key].shape) != tuple(param.shape):
                raise ValueError(
                    f"StageDiscriminator: head {k} {key!r} has shape "
                    f"{tuple(state[key].shape)}, expected {tuple(param.shape)}."
                )
        with torch.no_grad():
            for key, name in _HEAD_LAYOUT.items():
                getattr(self, name)[k].copy_(state[key])

    def extra_repr(self) -> str:
        return f"obs_dim={self.obs_dim}, n_stages={self.n_stages}, hidden={self.hidden}"
