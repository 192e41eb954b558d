"""``benchmarks/bench_drs_overhead.py --compile-disc``: the compiled step computes the discriminator's loss."""

from __future__ import annotations

import pytest
import torch
from repo_scripts import load_script
from tensordict import TensorDict

from torchrl_drs import DiscriminatorLoss, StageDiscriminator
from torchrl_drs.optim import DirectAdam


@pytest.mark.slow  # torch.compile: inductor compiles a C++ kernel (~5-25 s)
def test_compiled_disc_step_is_the_discriminator_loss_and_steps_only_active_heads():
    bench = load_script("benchmarks", "bench_drs_overhead")
    torch.manual_seed(0)
    k, n, d = 3, 64, 5
    disc = StageDiscriminator(d, k)
    has = torch.tensor([True, False, True])  # head 1 has no data: no gradient, no step
    batch = TensorDict(
        success=TensorDict(observation=torch.randn(k, n, d) + 1, batch_size=[k, n]),
        failure=TensorDict(observation=torch.randn(k, n, d) - 1, batch_size=[k, n]),
        has_data=has.unsqueeze(-1).expand(k, n),
        batch_size=[k, n],
    )
    with torch.no_grad():
        eager = DiscriminatorLoss(disc)(batch)["loss_discriminator"]
    before = [p.detach().clone() for p in disc.parameters()]
    step = bench.compiled_disc_step(disc, DirectAdam(disc.parameters(), lr=1e-2), batch)
    loss = step()
    torch.testing.assert_close(loss, eager, rtol=1e-6, atol=1e-7)
    # each parameter ("w1.0" = head 0's first weight, ...) moved iff its head had data
    for (name, p), p0 in zip(disc.named_parameters(), before, strict=True):
        head = int(name.split(".")[-1])
        assert torch.equal(p.detach(), p0) != bool(has[head]), name
    assert step() < loss  # a second step on the same batch lowers the loss
