"""The per-stage discriminator of DrS."""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["StageDiscriminator"]


class StageDiscriminator(nn.Module):
    """``K`` discriminator heads ``Linear(obs_dim, hidden) -> Sigmoid -> Linear(hidden, 1)``.

    Head ``k`` scores how much a next state looks like "success for stage k"
    (it belongs to a trajectory that went beyond stage ``k``) rather than
    "failure for stage k" (docs/method.md §3). The heads' weights are stored stacked
    (``weight1: [K, hidden, obs_dim]`` ...), so that all heads are evaluated in
    one batched matrix product instead of a Python loop over heads; each head is
    initialised exactly like an independent :class:`torch.nn.Linear` pair.

    Two bool masks of shape ``[K]`` are registered as buffers, so they are saved
    and loaded with the weights:

    - ``trained``: the head has taken at least one update; the DrS reward uses
      ``tanh(D_k)`` only for trained heads.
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
        self.weight1 = nn.Parameter(torch.empty(n_stages, hidden, obs_dim))
        self.bias1 = nn.Parameter(torch.empty(n_stages, hidden))
        self.weight2 = nn.Parameter(torch.empty(n_stages, 1, hidden))
        self.bias2 = nn.Parameter(torch.empty(n_stages, 1))
        self.register_buffer("trained", torch.zeros(n_stages, dtype=torch.bool))
        self.register_buffer("done", torch.zeros(n_stages, dtype=torch.bool))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Initialises every head like a pair of fresh ``nn.Linear`` layers."""
        with torch.no_grad():
            for w, b in ((self.weight1, self.bias1), (self.weight2, self.bias2)):
                fan_in = w.shape[-1]
                for k in range(self.n_stages):
                    nn.init.kaiming_uniform_(w[k], a=math.sqrt(5))
                bound = 1.0 / math.sqrt(fan_in)
                nn.init.uniform_(b, -bound, bound)
        self.trained.zero_()
        self.done.zero_()

    def _check_obs(self, obs: torch.Tensor) -> None:
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(
                f"StageDiscriminator: observation has {obs.shape[-1]} features, the "
                f"discriminator was built for obs_dim={self.obs_dim}. Check the "
                "observation key and that the stage indicators are appended."
            )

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
        obs = obs.to(self.weight1.dtype)
        h = torch.sigmoid(torch.einsum("...d,khd->...kh", obs, self.weight1) + self.bias1)
        return (h * self.weight2.squeeze(1)).sum(-1) + self.bias2.squeeze(-1)

    def logits_per_head(self, obs: torch.Tensor) -> torch.Tensor:
        """Evaluates head ``k`` on its own batch ``obs[k]``.

        Args:
            obs (torch.Tensor): ``[K, N, obs_dim]``.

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
        obs = obs.to(self.weight1.dtype)
        h = torch.sigmoid(torch.baddbmm(self.bias1.unsqueeze(1), obs, self.weight1.transpose(1, 2)))
        return torch.baddbmm(self.bias2.unsqueeze(1), h, self.weight2.transpose(1, 2)).squeeze(-1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Same as :meth:`logits`."""
        return self.logits(obs)

    def mark_all_trained(self) -> StageDiscriminator:
        """Marks every head trained and done (reward reuse: the heads are frozen).

        Examples:
            >>> StageDiscriminator(3, 2).mark_all_trained().trained
            tensor([True, True])
        """
        self.trained.fill_(True)
        self.done.fill_(True)
        return self

    def head_state_dict(self, k: int) -> dict[str, torch.Tensor]:
        """Head ``k`` in the layout of ``nn.Sequential(Linear, Sigmoid, Linear)``.

        Examples:
            >>> sorted(StageDiscriminator(3, 2).head_state_dict(0))
            ['0.bias', '0.weight', '2.bias', '2.weight']
        """
        return {
            "0.weight": self.weight1[k].detach().clone(),
            "0.bias": self.bias1[k].detach().clone(),
            "2.weight": self.weight2[k].detach().clone(),
            "2.bias": self.bias2[k].detach().clone(),
        }

    def load_head_state_dict(self, k: int, state: dict[str, torch.Tensor]) -> None:
        """Loads head ``k`` from the ``nn.Sequential(Linear, Sigmoid, Linear)`` layout.

        Examples:
            >>> a, b = StageDiscriminator(3, 2), StageDiscriminator(3, 2)
            >>> b.load_head_state_dict(1, a.head_state_dict(1))
            >>> bool((a.weight1[1] == b.weight1[1]).all())
            True
        """
        expected = {
            "0.weight": (self.hidden, self.obs_dim),
            "0.bias": (self.hidden,),
            "2.weight": (1, self.hidden),
            "2.bias": (1,),
        }
        for name, shape in expected.items():
            if name not in state:
                raise KeyError(f"StageDiscriminator: head {k} state lacks {name!r}.")
            if tuple(state[name].shape) != shape:
                raise ValueError(
                    f"StageDiscriminator: head {k} {name!r} has shape "
                    f"{tuple(state[name].shape)}, expected {shape}."
                )
        with torch.no_grad():
            self.weight1[k].copy_(state["0.weight"])
            self.bias1[k].copy_(state["0.bias"])
            self.weight2[k].copy_(state["2.weight"])
            self.bias2[k].copy_(state["2.bias"])

    def extra_repr(self) -> str:
        return f"obs_dim={self.obs_dim}, n_stages={self.n_stages}, hidden={self.hidden}"
