"""What the project's pure-torch batched envs share: done specs, seeding, masked resets."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs import EnvBase

__all__ = ["BatchedTorchEnv"]


class BatchedTorchEnv(EnvBase):
    """Base of :class:`NavigationEnv` and :class:`PointPickPlaceEnv`: a batch of envs held in tensors.

    Subclasses hold their state in tensors of shape ``[num_envs, ...]`` and implement
    ``_resample(mask)`` (start new episodes where ``mask`` is true, or everywhere for
    ``None``), ``_output()`` (the observation entries as a dict) and ``_step``. This
    class builds the done spec, owns the private :class:`torch.Generator` (``set_seed``)
    and implements ``_reset`` with torchrl's ``"_reset"`` mask protocol.

    Examples:
        >>> from torchrl_drs.envs import NavigationEnv
        >>> isinstance(NavigationEnv(num_envs=2), BatchedTorchEnv)
        True
    """

    def _init_batched(self, num_envs: int, device: torch.device, seed: int | None) -> None:
        """Done spec and generator; call at the end of the subclass's spec set-up."""
        b = (num_envs,)
        flag = Categorical(2, shape=(*b, 1), dtype=torch.bool, device=device)
        self.done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=b, device=device
        )
        self._gen = torch.Generator(device=device)
        self._set_seed(seed)

    def _resample(self, mask: torch.Tensor | None) -> None:
        raise NotImplementedError

    def _output(self) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def _reset_output(self) -> dict[str, torch.Tensor]:
        """The observation entries written at reset (by default those of a step)."""
        return self._output()

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            reset = tensordict.get("_reset", None)
            if reset is not None:
                mask = reset.reshape(self.batch_size).to(device=self.device, dtype=torch.bool)
        self._resample(mask)
        out = self._reset_output()
        not_done = torch.zeros(*self.batch_size, 1, dtype=torch.bool, device=self.device)
        out["done"] = not_done
        out["terminated"] = not_done.clone()
        out["truncated"] = not_done.clone()
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:  # a fresh, non-reproducible seed from torch's global generator
            seed = int(torch.empty((), dtype=torch.int64).random_())
        self._gen.manual_seed(int(seed))
