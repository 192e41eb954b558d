"""``benchmarks/bench_loop_limit.py``'s interleaved mode pairs the windows and leaves both loops' runs unchanged."""

from __future__ import annotations

import argparse

import pytest
import torch
from repo_scripts import computed_rows, load_script


@pytest.fixture(scope="module")
def bench():
    return load_script("benchmarks", "bench_loop_limit")


@pytest.mark.parametrize("lead", [False, True])
def test_interleaved_windows_pair_and_keep_each_loops_draws(bench, tmp_path, lead):
    from torchrl_drs.envs.toy.point_pick_place import make_demos
    from torchrl_drs.trainer import train

    torch.save(make_demos(4).to_dict(), demos := tmp_path / "demos.pt")
    # SAC updates from step 4096 (algo=sac_cpu): two measured windows of 1024 steps
    args = argparse.Namespace(
        total_steps=6144, log_every=1024, measure_from=4096, disc_batch_size=16, seed=0,
        ours_override=[], hand_direct_adam=False,
    )  # fmt: skip
    windows, hands = bench.run_interleaved(args, demos, tmp_path / "ours", ["hand"], lead=lead)
    assert [w["steps"] for w in windows["ours"]] == [1024, 1024]
    assert [w["steps"] for w in windows["hand"]] == [1024, 1024]
    assert all(w["wall"] > 0 and w["agent_update"] > 0 for w in windows["ours"] + windows["hand"])
    # ours: the same run as train() alone (the hand loop's draws came from its own stream)
    train(bench.compose(args, demos), tmp_path / "alone")
    assert computed_rows(tmp_path / "ours" / "metrics.csv") == computed_rows(
        tmp_path / "alone" / "metrics.csv"
    )
    # the hand loop: the same run as alone
    alone = bench.HandLoop(args, demos)
    alone.run(args.measure_from)
    assert hands["hand"].step == alone.step == 6144
    assert hands["hand"].last == alone.last
