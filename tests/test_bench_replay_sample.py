"""``benchmarks/bench_replay_sample.py`` times every measured sample's pieces, its flat sample is the same batch's, and the run is ``train()``'s alone."""

from __future__ import annotations

import argparse

import pytest
import torch
from repo_scripts import computed_rows, load_script
from tensordict import TensorDict
from torchrl.data import ReplayBuffer

from torchrl_drs import StageDiscriminator, StageRewardTransform
from torchrl_drs.reward import stage_reward


@pytest.fixture(scope="module")
def bench():
    return load_script("benchmarks", "bench_replay_sample")


def test_the_flat_sample_gathers_the_same_rows_and_reward(bench):
    from torchrl_drs.replay import GatherStorage

    torch.manual_seed(0)
    n, disc = 50, StageDiscriminator(4, 2)
    disc.mark_trained(torch.tensor([True, False]))
    rb = ReplayBuffer(storage=GatherStorage(100))
    rb.extend(
        TensorDict(
            observation=torch.randn(n, 4),
            next=TensorDict(
                observation=torch.randn(n, 4), stage=torch.randint(0, 3, (n, 1)), batch_size=[n]
            ),
            batch_size=[n],
        )
    )
    rows, reward, gather_s, reward_s = bench.flat_sample(
        rb, disc, 32, torch.Generator().manual_seed(1)
    )
    index = torch.randint(n, (32,), generator=torch.Generator().manual_seed(1))
    want = rb.storage.get(index)
    assert set(rows) == set(want.keys(True, True))
    assert all(torch.equal(rows[k], want[k]) for k in rows)
    expected = stage_reward(disc, want["next", "observation"], want["next", "stage"])
    torch.testing.assert_close(reward, expected)
    assert gather_s > 0 and reward_s > 0


def test_instrumented_run_times_each_sample_and_is_the_run_alone(bench, tmp_path):
    from torchrl_drs.envs.toy.point_pick_place import make_demos
    from torchrl_drs.trainer import train

    bll = load_script("benchmarks", "bench_loop_limit")
    torch.save(make_demos(4).to_dict(), demos := tmp_path / "demos.pt")
    # SAC updates from step 4096 (algo=sac_cpu: 8 per 128-step round); measured: 2 windows
    args = argparse.Namespace(
        total_steps=6144, log_every=1024, disc_batch_size=16, seed=0, ours_override=[]
    )
    from torchrl.data.replay_buffers.samplers import RandomSampler

    import torchrl_drs.trainer as trainer

    originals = (ReplayBuffer.sample, RandomSampler.sample, StageRewardTransform._reward)
    originals += (trainer.update_round,)
    with bench.instrumented(measure_from=4096, log_every=1024) as calls:
        train(bll.compose(args, demos), tmp_path / "timed")
    assert sorted(calls) == [4, 5]  # the rounds after step 4096, by window
    for window in calls.values():
        n = len(window["ours"])
        assert n == 8 * 1024 // 128  # every update of the window's 8 rounds
        for piece, _ in bench.OURS + bench.FLAT:
            assert len(window[piece]) == n and all(t > 0 for t in window[piece]), piece
        # the pieces sit inside the whole sample
        assert all(
            s + g + t < o
            for s, g, t, o in zip(
                window["sampler"],
                window["gather"],
                window["transform"],
                window["ours"],
                strict=True,
            )
        )
    # the wrappers are gone again
    after = (ReplayBuffer.sample, RandomSampler.sample, StageRewardTransform._reward)
    assert after + (trainer.update_round,) == originals
    train(bll.compose(args, demos), tmp_path / "alone")
    assert computed_rows(tmp_path / "timed" / "metrics.csv") == computed_rows(
        tmp_path / "alone" / "metrics.csv"
    )


def test_the_script_prints_its_table_and_last_line(bench, monkeypatch, capsys):
    import re
    import sys

    argv = ["bench_replay_sample.py", "--total-steps", "6144", "--measure-from", "4096"]
    argv += ["--log-every", "1024", "--disc-batch-size", "16"]
    monkeypatch.setattr(sys, "argv", argv)
    bench.main()
    out = capsys.readouterr().out
    assert "128 samples in 2 windows from step 4096" in out
    for _, label in bench.OURS + bench.FLAT:
        assert label in out
    assert re.fullmatch(
        r"ours/flat = \d+\.\d\d \(quartiles \d+\.\d\d-\d+\.\d\d\)", out.splitlines()[-1]
    )
