"""The SAC agent's options: a real update on random data, float32 and bf16 autocast."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_drs.agents import SACAgent, make_agent


def _batch(n: int = 64) -> TensorDict:
    return TensorDict(
        observation=torch.randn(n, 5),
        action=torch.rand(n, 2) * 2 - 1,
        next=TensorDict(
            observation=torch.randn(n, 5),
            reward=torch.randn(n, 1),
            done=torch.zeros(n, 1, dtype=torch.bool),
            terminated=torch.zeros(n, 1, dtype=torch.bool),
            batch_size=[n],
        ),
        batch_size=[n],
    )


def _fit(autocast: str | None, steps: int = 300) -> tuple[float, float, SACAgent]:
    torch.manual_seed(0)
    agent = make_agent(
        {"name": "sac", "hidden": 32, "depth": 2, "autocast": autocast},
        5,
        Bounded(-1.0, 1.0, shape=(2,)),
    )
    batch = _batch()
    first = float(agent.update(batch)["loss_qvalue"])
    for _ in range(steps):
        last = float(agent.update(batch)["loss_qvalue"])
    return first, last, agent


def test_bf16_autocast_update_keeps_float32_weights_and_learns_like_float32():
    first, last, agent = _fit("bf16")
    _, last32, _ = _fit(None)
    assert last < 0.8 * first  # the critics fit a fixed batch in bf16 too
    assert abs(last - last32) < 0.3 * last32, (last, last32)  # about as well as in float32
    params = list(agent.loss.qvalue_network_params.values(True, True))
    assert all(p.dtype == torch.float32 for p in params)


def test_autocast_choice_is_checked():
    with pytest.raises(ValueError, match="algo.autocast"):
        SACAgent(5, Bounded(-1.0, 1.0, shape=(2,)), autocast="fp8")
