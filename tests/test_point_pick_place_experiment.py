"""A short learn + reuse run of the point pick-and-place experiment driver (tiny budgets)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recipes"))
import point_pick_place_experiment  # noqa: E402

from torchrl_drs import load_reward  # noqa: E402


def test_learn_and_reuse_smoke(tmp_path):
    point_pick_place_experiment.main(
        [
            *("--seeds", "1", "--demos", "4", "--learn-steps", "14000", "--reuse-steps", "3000"),
            *("--eval-every", "2000", "--eval-episodes", "8", "--log-every", "2000"),
            *("--rewards", "drs,stage_offset", "--train-rewards", "drs", "--jobs", "1"),
            *("--out", str(tmp_path)),
        ]
    )
    results = (tmp_path / "results.md").read_text()
    assert "## Reuse on the TEST variant" in results and "## Reuse on the TRAIN variant" in results
    assert "| env steps | drs | stage_offset |" in results
    assert "steps to 80%" in results and "reach_grasped" in results
    assert (tmp_path / "curves_test.png").stat().st_size > 1000
    assert (tmp_path / "curves_train.png").stat().st_size > 1000
    disc, meta = load_reward(tmp_path / "learn-seed0" / "reward.pt")
    assert meta["n_stages"] == 3 and meta["task_family"] == "point_pick_place"
    # 128 envs x 100-step episodes: the first episodes end at 12.8k steps; then heads train
    assert disc.trained.any()
    for run in ("reuse-test-drs-seed0", "reuse-test-stage_offset-seed0", "reuse-train-drs-seed0"):
        assert (tmp_path / run / "metrics.csv").is_file()
