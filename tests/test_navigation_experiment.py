"""A short learn-on-A / reuse-on-B run of the navigation experiment (tiny budgets)."""

from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recipes"))
import navigation_experiment  # noqa: E402

from torchrl_drs import load_reward  # noqa: E402


def test_learn_and_reuse_smoke(tmp_path):
    navigation_experiment.main(
        [
            "--seeds",
            "1",
            "--learn-steps",
            "2000",
            "--reuse-steps",
            "1000",
            "--eval-every",
            "500",
            "--eval-episodes",
            "50",
            "--jobs",
            "1",
            "--out",
            str(tmp_path),
        ]
    )
    results = (tmp_path / "results.md").read_text()
    assert "| drs | sparse | stage_offset |" in results
    assert (tmp_path / "curves.png").stat().st_size > 1000
    assert (tmp_path / "reward_map.png").stat().st_size > 1000
    disc, meta = load_reward(tmp_path / "learn-seed0" / "reward.pt")
    assert (
        meta["n_stages"] == 1
        and meta["task_family"] == "navigation"
        and meta["indicator_names"] == []
    )
    assert disc.trained.all()  # the one head took discriminator steps
    # the reuse run on map B trained on the learned reward: one stage, so r in [-2 - 1/3, -1]
    rows = (tmp_path / "reuse-drs-seed0" / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    col = header.index("train/sampled_reward")
    sampled = [float(r.split(",")[col]) for r in rows[1:] if r.split(",")[col]]
    assert sampled and all(-2 - 1 / 3 <= x <= -1 for x in sampled)
    assert torch.isfinite(torch.tensor(sampled)).all()
