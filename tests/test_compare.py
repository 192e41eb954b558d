"""drs-compare end to end at tiny budgets: the sweep, its jobs, the report, a rerun that skips finished runs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torchrl_drs import load_reward
from torchrl_drs.comparison import git_commit

#: ``drs-compare`` as installed (``[project.scripts]``), also from a source tree without the script.
COMPARE = [
    sys.executable,
    "-c",
    "import sys; sys.argv[0] = 'drs-compare'; from torchrl_drs.cli import compare; sys.exit(compare())",
]


def drs_compare(*args: str, timeout: int = 900) -> str:
    proc = subprocess.run(
        [*COMPARE, *args], capture_output=True, text=True, timeout=timeout, env=_env()
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-5000:]
    return proc.stdout


def _env() -> dict[str, str]:
    import os

    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    return env


def sampled_rewards(run_dir: Path) -> list[float]:
    with (run_dir / "metrics.csv").open() as f:
        col = "train/sampled_reward"
        return [float(r[col]) for r in csv.DictReader(f) if r.get(col)]


NAV_TINY = [
    "experiment=navigation",
    *("learn.steps=2000", "reuse.steps=1000", "eval.every=500", "eval.episodes=50"),
    *("log_every=500", "seed=0", "hydra.launcher.n_jobs=1"),
]


@pytest.fixture(scope="module")
def nav_sweep(tmp_path_factory) -> tuple[Path, str]:
    sweep = tmp_path_factory.mktemp("nav")
    return sweep, drs_compare(*NAV_TINY, f"hydra.sweep.dir={sweep}")


def test_navigation_sweep_learns_reuses_and_reports(nav_sweep):
    sweep, out = nav_sweep
    results = (sweep / "results.md").read_text()
    assert "| drs | " in results and "| stage_offset | " in results and "| sparse | " in results
    assert "steps to 50% (per seed)" in results and "steps to 90% (per seed)" in results
    assert "drs vs sparse, final success" in results and "One seed: too few" in results
    command = next(line.strip() for line in results.splitlines() if "drs-compare " in line)
    assert set(command.split()[1:]) == set(NAV_TINY)  # the exact command (hydra.* first)
    assert "| drs | " in out and "# Comparison on the navigation family" in out  # printed too

    job = json.loads((sweep / "drs-seed0" / "job.json").read_text())
    assert job["commit"] == git_commit() and f"Measured at commit {job['commit']};" in results
    for png in ("curves_test.png", "reward_drs_seed0_map.png", "reward_drs_seed0_test.png"):
        assert (sweep / png).stat().st_size > 1000, png
    disc, meta = load_reward(sweep / "drs-seed0" / "learn" / "reward.pt")
    assert meta["n_stages"] == 1 and meta["task_family"] == "navigation"
    assert meta["indicator_names"] == [] and disc.trained.all()
    # the reuse run on map B trained on the learned reward: one stage, r in [-2 - 1/3, -1]
    sampled = sampled_rewards(sweep / "drs-seed0" / "reuse-test")
    assert sampled and all(-2 - 1 / 3 <= x <= -1 for x in sampled)
    assert all(-2 <= x <= -1 for x in sampled_rewards(sweep / "stage_offset-seed0" / "reuse-test"))
    assert not (sweep / "sparse-seed0" / "learn").exists()  # baselines do not learn
    rows = json.loads((sweep / "rows.json").read_text())
    assert set(rows["variants"]["test"]) == {"drs", "stage_offset", "sparse"}


def test_rerun_of_a_finished_sweep_skips_its_runs_and_reports_the_same(nav_sweep):
    sweep, _ = nav_sweep
    before = json.loads((sweep / "rows.json").read_text())
    out = drs_compare(*NAV_TINY, f"hydra.sweep.dir={sweep}", "pictures=false")
    assert out.count("finished earlier: skipped") == 4  # 1 learning + 3 reuse runs
    assert json.loads((sweep / "rows.json").read_text()) == before
    # the report's time is the runs' (from their done.json), not the skipping rerun's
    from torchrl_drs.comparison_report import read_jobs, runs_wall_s

    walls = [json.loads(p.read_text())["wall_s"] for p in sweep.glob("*/*/done.json")]
    assert len(walls) == 4 and runs_wall_s(read_jobs(sweep)) == pytest.approx(sum(walls))
    line = next(
        x for x in (sweep / "results.md").read_text().splitlines() if x.startswith("Command")
    )
    assert f"the runs {sum(walls) / 60:.1f} min in all" in line and "this invocation" in line


def test_report_of_a_sweep_without_a_baseline_says_there_is_no_comparison(nav_sweep, tmp_path):
    import shutil

    from torchrl_drs.cli import compare_report

    sweep, _ = nav_sweep
    shutil.copytree(sweep / "drs-seed0", tmp_path / "drs-seed0")  # the learned reward's job only
    job_file = tmp_path / "drs-seed0" / "job.json"
    job = json.loads(job_file.read_text())
    job["commit"] = "fedcba987654"  # a later invocation wrote the job file (e.g. a rerun)...
    job_file.write_text(json.dumps(job))
    for done_file in (tmp_path / "drs-seed0").glob("*/done.json"):
        done = json.loads(done_file.read_text())
        assert done["commit"] == git_commit()  # each phase records the commit it ran at
        done["commit"] = "0123456789ab"  # ...but the runs ran at another commit
        done_file.write_text(json.dumps(done))
    compare_report([str(tmp_path)])
    results = (tmp_path / "results.md").read_text()
    assert "| drs | " in results and "drs vs " not in results
    assert "no comparison: the sweep has no baseline reward" in results
    assert "Measured at commit 0123456789ab;" in results  # the runs' commit, not the report's
    (tmp_path / "drs-seed0" / "learn" / "done.json").write_text(json.dumps({"step": 1.0}))
    compare_report([str(tmp_path)])  # a phase finished before commits were recorded: its job's
    results = (tmp_path / "results.md").read_text()
    assert "Measured at commits 0123456789ab, fedcba987654 (the runs differ" in results


def test_point_pick_place_sweep_with_both_variants(tmp_path):
    """3 stages and one stage, demos, reuse on test and train; the report's per-stage reach columns."""
    drs_compare(
        *("learn.steps=14000", "reuse.steps=3000", "eval.every=1000", "eval.episodes=8"),
        *("log_every=2000", "demos.count=4", "rewards=drs,one_stage,gail_stages,stage_offset"),
        "seed=0",
        *("variants=[test,train]", "inspect_episodes=4", f"hydra.sweep.dir={tmp_path}"),
    )
    results = (tmp_path / "results.md").read_text()
    assert "## Reuse on the test variant (`point_pick_place_test`)" in results
    assert "## Reuse on the train variant (`point_pick_place_train`)" in results
    assert "final reach grasped" in results and "final reach placed" in results
    assert "drs vs stage_offset, final stage progress" in results
    for png in ("curves_test.png", "curves_train.png", "reward_drs_seed0_test.png"):
        assert (tmp_path / png).stat().st_size > 1000, png
    assert "demo and random-policy episodes" in results
    disc, meta = load_reward(tmp_path / "drs-seed0" / "learn" / "reward.pt")
    assert meta["n_stages"] == 3 and meta["task_family"] == "point_pick_place"
    # 128 envs x 100-step episodes: the first episodes end at 12.8k steps; then heads train
    assert disc.trained.any()
    demos = torch.load(
        tmp_path / "drs-seed0" / "demos_point_pick_place_train.pt", weights_only=True
    )
    assert demos  # the job wrote its scripted demos
    # one-stage DrS learned from the same demos without the indicator features
    one = torch.load(
        tmp_path / "one_stage-seed0" / "demos_point_pick_place_train_one_stage.pt",
        weights_only=True,
    )
    assert one["observation"].shape[-1] == demos["observation"].shape[-1] - 2
    assert one["next"]["stage"].max() == 1 and one["next"]["stage"].sum() == 4  # 4 successes
    _, meta = load_reward(tmp_path / "one_stage-seed0" / "learn" / "reward.pt")
    assert meta["n_stages"] == 1
    assert "| one_stage | " in results and "| n/a | n/a |" in results  # no stage reach
    assert "drs vs one_stage" not in results  # both learned: each is compared with baselines
    assert "Learned reward `gail_stages`: no pictures (its formulation is not drawn)." in results
    for run in ("drs-seed0/reuse-test", "drs-seed0/reuse-train", "stage_offset-seed0/reuse-test"):
        assert (tmp_path / run / "done.json").is_file(), run


def test_unknown_variant_is_refused_naming_the_key(tmp_path):
    proc = subprocess.run(
        [*COMPARE, *NAV_TINY, "rewards=sparse", "variants=[tset]", f"hydra.sweep.dir={tmp_path}"],
        capture_output=True,
        text=True,
        timeout=300,
        env=_env(),
    )
    assert proc.returncode != 0
    assert "config key 'variants'" in proc.stderr and "tset" in proc.stderr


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


def test_halfcheetah_experiment_reports_the_human_return_beside_success(tmp_path):
    """experiment=halfcheetah (G.2) composes and runs; success and the env's own return are reported."""
    tiny = [
        "algo.agent.gamma=0.99",
        "algo.agent.hidden=16",
        "algo.collector.num_envs=4",
        "algo.collector.train_every=32",
        "algo.collector.learning_starts=64",
        "task.env.max_steps=40",
    ]
    drs_compare(
        *("experiment=halfcheetah", "rewards=dense,sparse", "seed=0", "reuse.steps=640"),
        *("eval.every=320", "eval.episodes=2", "log_every=320", "hydra.launcher.n_jobs=1"),
        "overrides=[" + ",".join(f'"{o}"' for o in tiny) + "]",
        f"hydra.sweep.dir={tmp_path}",
    )
    results = (tmp_path / "results.md").read_text()
    assert "## Reuse on the test variant (`halfcheetah_test`)" in results
    assert "Final env return (the env's own reward" in results
    rows = json.loads((tmp_path / "rows.json").read_text())["variants"]["test"]
    # under reward=dense the env's return is the reward the agent was trained on
    dense = [
        r for r in csv.DictReader((tmp_path / "dense-seed0" / "reuse-test" / "metrics.csv").open())
    ]
    last = [r for r in dense if r.get("eval/env_return")][-1]
    assert float(last["eval/env_return"]) == pytest.approx(float(last["eval/return"]))
    assert rows["dense"]["env_return"] == [pytest.approx(float(last["eval/env_return"]))]
    assert len(rows["sparse"]["env_return"]) == 1


@pytest.mark.parametrize(
    ("rewards", "n_jobs"),
    [("sparse,semi_sparse,stage_offset", 2), ("sparse,semi_sparse", 3)],
    ids=["a-queued-job", "an-idle-worker"],
)
def test_sigterm_to_a_local_sweep_stops_its_running_jobs_and_starts_no_queued_one(
    tmp_path, rewards, n_jobs
):
    """kill <drs-compare pid>: the running jobs checkpoint and stop, a queued job never runs,
    and an idle worker is not signalled (loky would answer its death by killing the pool)."""
    import os
    import signal
    import time

    proc = subprocess.Popen(
        [
            *COMPARE,
            *("experiment=point_pick_place", f"rewards={rewards}", "seed=0"),
            *("reuse.steps=400000", "eval.every=100000", "eval.episodes=8", "log_every=4096"),
            *("checkpoints=100", f"hydra.launcher.n_jobs={n_jobs}", f"hydra.sweep.dir={tmp_path}"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=_env(),
    )
    running = [
        tmp_path / f"{r}-seed0" / "reuse-test" / "checkpoints" for r in ("sparse", "semi_sparse")
    ]
    deadline = time.monotonic() + 300
    while not all(d.is_dir() and any(d.glob("checkpoint-*")) for d in running):
        assert proc.poll() is None and time.monotonic() < deadline, "the jobs did not start"
        time.sleep(1)
    os.kill(proc.pid, signal.SIGTERM)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode != 0
    assert "SIGTERM: passed on to the 2 running jobs" in out, out[-3000:]
    assert out.count("stopped by SIGTERM") == 2 and "TerminatedWorkerError" not in out, out[-3000:]
    time.sleep(5)  # an orphaned worker would go on to a queued job now
    assert not (tmp_path / "stage_offset-seed0" / "reuse-test").exists()
    assert not list(tmp_path.glob("*/reuse-test/done.json"))  # nothing ran to its end
    for d in running:  # each stopped run left a checkpoint to continue from
        assert any(d.glob("checkpoint-*"))


def test_plot_runs_recipe_draws_published_runs_and_refuses_mismatched_ones(tmp_path, capsys):
    """``recipes/plot_runs.py`` on the published pick-and-place reuse CSVs (real runs)."""
    from test_inspect import _recipe

    module = _recipe("plot_runs")
    results = Path(__file__).parents[1] / "recipes" / "results" / "pick_place"
    drs = [results / f"metrics_reuse_drs_sized_demo_ratio_seed1reward_seed{s}.csv" for s in (0, 1)]
    dense = results / "metrics_reuse_dense_sized_demo_ratio_seed1.csv"
    out = tmp_path / "curves.png"
    table = module.main(
        [
            "--key",
            "train/success_rate",
            "--max-step",
            "200000",
            "--out",
            str(out),
            "DrS=" + ",".join(map(str, drs)),
            f"dense={dense}",
        ]
    )
    assert out.stat().st_size > 0
    assert table[0] == "| env steps | DrS | dense |"
    # one row per 10k window up to 200k; the cells are the runs' own windows
    want = {}
    for name, paths in (("DrS", drs), ("dense", [dense])):
        per_run = [module.read_curve(p, "train/success_rate", 200000) for p in paths]
        want[name] = [sum(r[1][-1] for r in per_run) / len(per_run)]
    last = table[-1].split(" | ")
    assert last[0] == "| 200000"
    assert abs(float(last[1].split(" +- ")[0]) - want["DrS"][0]) < 0.005
    assert abs(float(last[2].split(" +- ")[0]) - want["dense"][0]) < 0.005
    # a run logged every 50k (the eval column, copied) cannot be averaged with one logged
    # every 10k; as a curve of its own it can share the figure, in its own rows
    evals = tmp_path / "evals.csv"
    with drs[0].open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("eval/success_rate")]
    with evals.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["step", "train/success_rate"])
        w.writeheader()
        w.writerows({"step": r["step"], "train/success_rate": r["eval/success_rate"]} for r in rows)
    with pytest.raises(ValueError, match="the runs of one curve \\('a'\\) need the same"):
        module.main(["--key", "train/success_rate", "--out", str(out), f"a={drs[0]},{evals}"])
    mixed = module.main(
        ["--key", "train/success_rate", "--out", str(out), f"a={drs[0]}", f"b={evals}"]
    )
    eval_steps, eval_values = module.read_curve(evals, "train/success_rate")
    train_steps, _ = module.read_curve(drs[0], "train/success_rate")
    assert len(mixed) == 2 + len(set(eval_steps) | set(train_steps))
    at_10k = next(line for line in mixed if line.startswith("| 10000 |")).split(" | ")
    assert at_10k[2] == "n/a |"  # b logged no 10k point
    at_50k = next(line for line in mixed if line.startswith("| 50000 |")).split(" | ")
    assert at_50k[2] == f"{eval_values[eval_steps.index(50000)]:.2f} +- 0.00 |"
    with pytest.raises(ValueError, match="outside \\[0, 1\\]"):
        module.main(["--key", "train/sampled_reward", "--out", str(out), f"a={drs[0]}"])
    low = tmp_path / "low.png"  # a lower y axis for curves that stay low; not past a rate's range
    module.main(["--key", "train/success_rate", "--ymax", "0.25", "--out", str(low), f"a={drs[0]}"])
    assert low.stat().st_size > 0
    with pytest.raises(ValueError, match="ymax must be in \\(0, 1\\]"):
        module.main(
            ["--key", "train/success_rate", "--ymax", "2", "--out", str(low), f"a={drs[0]}"]
        )
