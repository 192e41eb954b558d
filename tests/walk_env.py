"""A tiny batched env used by the tests: a walker on a line with two stage events.

Position starts at 0; action in [-1, 1] moves it by 0.25 * action; ``passed_a`` is
true when position > 1 and ``success`` when position > 2 (which terminates). It is
a real torchrl ``EnvBase`` (specs, auto-reset through ``_reset`` masks), written in
a few lines so the core components can be tested without a simulator.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase


class WalkEnv(EnvBase):
    def __init__(self, num_envs: int = 2, max_steps: int = 20, seed: int = 0):
        super().__init__(batch_size=torch.Size([num_envs]))
        self.max_steps = max_steps
        b = (num_envs,)
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*b, 2)),
            passed_a=Categorical(2, shape=b, dtype=torch.bool),
            success=Categorical(2, shape=b, dtype=torch.bool),
            shape=b,
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(*b, 1))
        self.reward_spec = Unbounded(shape=(*b, 1))
        self.done_spec = Composite(
            done=Categorical(2, shape=(*b, 1), dtype=torch.bool),
            terminated=Categorical(2, shape=(*b, 1), dtype=torch.bool),
            truncated=Categorical(2, shape=(*b, 1), dtype=torch.bool),
            shape=b,
        )
        self._pos = torch.zeros(num_envs)
        self._t = torch.zeros(num_envs, dtype=torch.long)
        self._gen = torch.Generator().manual_seed(seed)

    def _obs(self) -> TensorDict:
        return TensorDict(
            observation=torch.stack([self._pos, self._t.float() / self.max_steps], -1),
            passed_a=self._pos > 1.0,
            success=self._pos > 2.0,
            batch_size=self.batch_size,
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = torch.ones(self.batch_size, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(self.batch_size)
        self._pos = torch.where(mask, torch.zeros_like(self._pos), self._pos)
        self._t = torch.where(mask, torch.zeros_like(self._t), self._t)
        out = self._obs()
        out["done"] = torch.zeros((*self.batch_size, 1), dtype=torch.bool)
        out["terminated"] = out["done"].clone()
        out["truncated"] = out["done"].clone()
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._pos = self._pos + 0.25 * tensordict["action"].squeeze(-1).clamp(-1, 1)
        self._t = self._t + 1
        out = self._obs()
        terminated = out["success"].unsqueeze(-1)
        truncated = (self._t >= self.max_steps).unsqueeze(-1) & ~terminated
        out["reward"] = out["success"].float().unsqueeze(-1)
        out["terminated"] = terminated
        out["truncated"] = truncated
        out["done"] = terminated | truncated
        return out

    def _set_seed(self, seed: int | None) -> None:
        self._gen.manual_seed(0 if seed is None else seed)
