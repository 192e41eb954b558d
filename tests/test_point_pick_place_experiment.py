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


def test_short_learning_run_discriminator_accuracy_rises(tmp_path):
    """drs-learn on the point task with demos: the heads' accuracy grows as they train."""
    import csv

    import torch
    from hydra import compose, initialize_config_module

    from torchrl_drs.envs.toy.point_pick_place import make_demos
    from torchrl_drs.trainer import train

    demos = tmp_path / "demos.pt"
    torch.save(make_demos(20).to_dict(), demos)
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(
            "learn",
            overrides=[
                "task=point_pick_place_train",
                "algo=sac_cpu",
                f"demos={demos}",
                "task.env.max_steps=25",  # episodes end every 25 steps: the buffers fill early
                "reward.disc.batch_size=256",
                "total_steps=16384",
                "log_every=2048",
                "eval.every=0",
                "eval.episodes=0",
                "checkpoint.every=16384",
                "progress=false",
            ],
        )
    train(cfg, tmp_path / "run")
    with (tmp_path / "run" / "metrics.csv").open() as f:
        acc = [
            float(r["disc/accuracy_head2"])
            for r in csv.DictReader(f)
            if r.get("disc/accuracy_head2")
        ]
    assert len(acc) >= 4, acc
    assert sum(acc[-2:]) / 2 > acc[0] + 0.1, acc  # the top head learns demos vs the agent's states
