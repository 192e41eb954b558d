"""No device-to-host read per update in the training round (issue: GPU path, item 7).

On a GPU every ``.item()`` / ``bool()`` / ``int()`` / ``float()`` of a device tensor waits
for the device. They all dispatch ``aten._local_scalar_dense``, on the CPU too, so a
dispatch mode counts them here; each read is attributed to the innermost frame of this
library or of torchrl, and there must be none: ours, and torchrl's (its ``TanhNormal``
read 3 values per construction, 6 per SAC update, until ``DirectSACLoss`` stopped
building it in the update).
"""

from __future__ import annotations

import collections
import traceback

import pytest
import torch
from hydra import compose, initialize_config_module
from tiny_point import TINY
from torch.utils._python_dispatch import TorchDispatchMode

import torchrl_drs.objectives
import torchrl_drs.reward
import torchrl_drs.trainer as trainer_module
from torchrl_drs.envs.toy.point_pick_place import make_demos


class _HostReads(TorchDispatchMode):
    def __init__(self) -> None:
        super().__init__()
        self.where: collections.Counter[str] = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func is torch.ops.aten._local_scalar_dense.default:
            frames = [
                f
                for f in traceback.extract_stack()
                if "torchrl_drs" in f.filename or "/torchrl/" in f.filename
            ]
            f = frames[-1] if frames else None
            self.where["?" if f is None else f"{f.filename}:{f.lineno}"] += 1
        return func(*args, **(kwargs or {}))


@pytest.mark.parametrize("reward", ["drs", "gail_stages"])
def test_an_update_round_reads_nothing_back_from_the_device(tmp_path, monkeypatch, reward):
    # the accelerator's paths of the sample-time reward (no eager stage check) and of
    # the non-finite guard (the step skipped on the device, read back once per round)
    monkeypatch.setattr(torchrl_drs.reward, "_check_on_host", lambda stage: False)
    monkeypatch.setattr(torchrl_drs.objectives, "_reads_are_free", lambda t: False)
    counted: dict[str, object] = {}
    real = trainer_module.update_round

    def update_round(agent, rb, n_updates, state, window, learning=None):
        if state.updates >= 16 and "reads" not in counted:  # the discriminator trains by now
            with _HostReads() as reads:
                real(agent, rb, n_updates, state, window, learning)
            counted.update(reads=reads.where, updates=n_updates)
            return None
        return real(agent, rb, n_updates, state, window, learning)

    monkeypatch.setattr(trainer_module, "update_round", update_round)
    demos = tmp_path / "demos.pt"
    torch.save(make_demos(20, variant="train", seed=0).to_dict(), demos)
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        overrides = [*TINY, "total_steps=3072", f"reward={reward}", f"demos={demos}"]
        cfg = compose("learn", overrides=overrides)
    trainer_module.train(cfg, tmp_path / "run")
    reads = dict(counted["reads"])
    assert counted["updates"] >= 2
    assert not reads, f"host reads (where: how many) during an update round: {reads}"


def test_a_bad_stage_on_an_accelerator_gives_a_nan_reward_not_a_read(monkeypatch):
    from torchrl_drs import StageDiscriminator, stage_reward

    disc = StageDiscriminator(obs_dim=2, n_stages=2)
    obs, stage = torch.zeros(3, 2), torch.tensor([0, 3, 2])
    with pytest.raises(ValueError, match=r"stage values must be in 0..2 .* got \[0, 3\]"):
        stage_reward(disc, obs, stage)  # on the CPU: checked at once
    monkeypatch.setattr(torchrl_drs.reward, "_check_on_host", lambda stage: False)
    r = stage_reward(disc, obs, stage).squeeze(-1)
    assert torch.isnan(r[1]) and torch.isfinite(r[[0, 2]]).all()
