"""The Hydra recipes end to end on real ManiSkill3 PickCube-v1 (tiny budgets, CPU)."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module

from torchrl_drs.rundir import MANIFEST, find_intact_checkpoint
from torchrl_drs.trainer import ConfigError, validate_config

BIN = Path(sys.executable).parent
TINY = [
    "algo.collector.num_envs=4",
    "algo.collector.train_every=16",
    "algo.replay.batch_size=64",
    "algo.agent.hidden=32",
    "algo.agent.depth=2",
    "algo.collector.learning_starts=200",
    "reward.disc.batch_size=64",
    "log_every=200",
    "eval.every=400",
    "eval.episodes=2",
    "eval.num_envs=2",
    "task.env.max_episode_steps=25",
    "progress=false",
]


def run(
    cmd: str, *args: str, check: bool = True, timeout: float = 300
) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "0"}
    proc = subprocess.run(
        [str(BIN / cmd), *args], capture_output=True, text=True, timeout=timeout, env=env
    )
    if check and proc.returncode != 0:
        raise AssertionError(
            f"{cmd} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        )
    return proc


def read_metrics(run_dir: Path) -> list[dict[str, str]]:
    with (run_dir / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def learned(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("learn")
    proc = run(
        "drs-learn", *TINY, "total_steps=800", "checkpoint.every=400", f"hydra.run.dir={run_dir}"
    )
    assert "reward artifact" in proc.stdout
    return run_dir


def test_learn_writes_artifact_config_metrics_checkpoints(learned):
    assert (learned / "reward.pt").is_file()
    assert (learned / "config.yaml").is_file()
    rows = read_metrics(learned)
    steps = [int(r["step"]) for r in rows]
    assert steps == sorted(steps) and steps[-1] == 800
    assert any(r.get("eval/success_rate") not in (None, "") for r in rows)
    assert any(r.get("disc/buffer0") not in (None, "", "0") for r in rows)  # stage buffers filled
    assert (
        sorted(p.name for p in (learned / "checkpoints").iterdir())[-1] == "checkpoint-000000000800"
    )
    from torchrl_drs import load_reward

    disc, meta = load_reward(learned / "reward.pt")
    assert meta["n_stages"] == 3 and meta["indicator_names"] == ["grasped", "placed"]
    assert meta["task_family"] == "pick_cube" and meta["steps"] == 800


def test_reuse_loads_artifact_and_trains(learned, tmp_path):
    proc = run(
        "drs-reuse",
        *TINY,
        "total_steps=400",
        f"reward.checkpoint={learned / 'reward.pt'}",
        f"hydra.run.dir={tmp_path}",
    )
    assert "reusing reward" in proc.stdout and "frozen" in proc.stdout
    rows = read_metrics(tmp_path)
    assert int(rows[-1]["step"]) == 400
    # SAC trained on the learned reward (in [-2 - 1/9, -1]), not on the env's sparse one (in [0, 1])
    sampled = [float(r["train/sampled_reward"]) for r in rows if r.get("train/sampled_reward")]
    assert sampled and all(-2 - 1 / 9 <= x <= -1 for x in sampled)
    assert not (tmp_path / "reward.pt").exists()


def test_reuse_refuses_artifact_of_another_layout(learned, tmp_path):
    proc = run(
        "drs-reuse",
        *TINY,
        "total_steps=400",
        "reward.one_stage=true",
        f"reward.checkpoint={learned / 'reward.pt'}",
        f"hydra.run.dir={tmp_path}",
        check=False,
    )
    assert proc.returncode != 0
    assert "trained on 44 features, the env gives 42" in proc.stderr
    assert not (tmp_path / "metrics.csv").exists()  # failed before any training


def test_killed_run_resumes_where_it_stopped(tmp_path):
    args = [*TINY, "total_steps=2400", "checkpoint.every=400", f"hydra.run.dir={tmp_path}"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    log = (tmp_path / "killed.log").open(
        "w"
    )  # a file, not a pipe nobody reads (it would block the run)
    proc = subprocess.Popen(
        [str(BIN / "drs-learn"), *args], stdout=log, stderr=subprocess.STDOUT, env=env
    )
    ckpts = tmp_path / "checkpoints"
    # killed once the 800-step checkpoint is complete (its manifest is written last): a
    # kill while a checkpoint is still being written leaves it incomplete, and the
    # resume rightly falls back to the one before
    complete = ckpts / "checkpoint-000000000800" / MANIFEST
    deadline = time.time() + 240
    while time.time() < deadline:
        if complete.exists():
            break
        if proc.poll() is not None:
            pytest.fail(
                f"the run ended before it could be killed:\n{(tmp_path / 'killed.log').read_text()[-3000:]}"
            )
        time.sleep(0.2)
    else:
        proc.kill()
        pytest.fail(f"no checkpoint appeared:\n{(tmp_path / 'killed.log').read_text()[-3000:]}")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_rows = read_metrics(tmp_path)
    with warnings.catch_warnings():  # a later checkpoint the kill cut short is skipped
        warnings.simplefilter("ignore", RuntimeWarning)
        last_ckpt = int(find_intact_checkpoint(ckpts).name.split("-")[1])
    assert 800 <= last_ckpt < 2400
    out = run("drs-learn", *args, "resume=true")
    assert "resumed from" in out.stdout and f"at env step {last_ckpt}" in out.stdout
    rows = read_metrics(tmp_path)
    steps = [int(r["step"]) for r in rows]
    # the curve continues from the checkpoint: no step logged twice (but the final eval row), none lost
    train_steps = [
        int(r["step"]) for r in rows if r.get("train/alpha") or r.get("time/env_steps_per_s")
    ]
    assert train_steps == sorted(set(train_steps))
    assert steps[-1] == 2400
    before = [r for r in killed_rows if int(r["step"]) <= last_ckpt]
    kept = [r for r in rows if int(r["step"]) <= last_ckpt]
    assert len(kept) == len(before) > 0
    # later columns may have been added; the old values are intact
    for old, new in zip(before, kept, strict=True):
        assert {k: new.get(k, "") for k in old} == old


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["total_steps=-5"], "'total_steps': expected a positive integer, got -5"),
        (
            ["algo.collector.train_every=10"],
            "'algo.collector.train_every': expected a multiple of algo.collector.num_envs=16",
        ),
        (["reward.formulation=bogus"], "'reward.formulation'"),
        (["task.env._target_=os.system"], "only the project's own classes"),
        (["algo.agent._target_=os.system"], "'algo.agent._target_'"),
        (
            ["+algo.num_envs=8"],
            "'algo.num_envs': expected no value (the key moved to 'algo.collector.num_envs')",
        ),
        (["algo.utd=???"], "'algo.utd': expected a value"),
        (["eval.episodes=-1"], "'eval.episodes'"),
    ],
)
def test_bad_configs_fail_before_training(overrides, message):
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose("learn", overrides=overrides)
    with pytest.raises(ConfigError) as err:
        validate_config(cfg)
    assert message.lower() in str(err.value).lower()


def test_moved_key_on_the_command_line_names_its_new_key(tmp_path):
    proc = run("drs-learn", "algo.num_envs=8", f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode != 0
    assert "'algo.num_envs'" in proc.stderr and "`algo.collector.num_envs=8`" in proc.stderr
    assert not (tmp_path / "metrics.csv").exists()


def test_reuse_without_checkpoint_and_unknown_group(tmp_path):
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose("reuse")
    with pytest.raises(ConfigError, match="reward.checkpoint.*Run drs-learn first"):
        validate_config(cfg)
    proc = run("drs-learn", "task=nope", f"hydra.run.dir={tmp_path}", check=False)
    assert proc.returncode != 0 and "nope" in proc.stderr and "task" in proc.stderr


def test_multirun_sweep_over_baseline_rewards(tmp_path):
    rewards = ["sparse", "dense", "semi_sparse", "stage_offset", "sparse_stages"]
    run(
        "drs-reuse",
        "-m",
        f"reward={','.join(rewards)}",
        *[a for a in TINY if not a.startswith("reward.")],
        "total_steps=64",
        "algo.collector.learning_starts=32",
        "log_every=32",
        "eval.episodes=0",
        f"hydra.sweep.dir={tmp_path}",
    )
    for name in rewards:
        rows = read_metrics(tmp_path / f"pick_cube-{name}-seed0")
        sampled = [float(r["train/sampled_reward"]) for r in rows if r.get("train/sampled_reward")]
        assert sampled, name
        if name == "stage_offset":
            assert all(-2 <= x <= -1 for x in sampled)
        elif name in ("sparse", "sparse_stages", "dense"):  # dense: normalized_dense
            assert all(0 <= x <= 1 for x in sampled)
        else:  # semi-sparse = stage >= 0
            assert all(x >= 0 for x in sampled)


@pytest.mark.parametrize(
    ("agent", "message"),
    [
        # DQN checks each update at once
        (
            ["task=navigation_test", "algo=dqn", "algo.collector.learning_starts=64"],
            r"non-finite loss at env step \d+",
        ),
        # SAC on the CPU checks at once too (its device-side skip, read back per round, is
        # the accelerator path: tests/test_agents.py)
        (
            [
                "task=point_pick_place_test",
                "algo=sac_cpu",
                "algo.collector.num_envs=16",
                "algo.collector.learning_starts=256",
            ],
            r"SAC update: non-finite \[.*\] \(the step was not taken\) at env step \d+",
        ),
    ],
    ids=["dqn", "sac"],
)
def test_non_finite_loss_stops_after_checkpoint(tmp_path, agent, message):
    """An absurd learning rate makes the TD loss overflow: the run stops with the step, after a checkpoint."""
    from torchrl_drs.trainer import NonFiniteError, train

    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(
            "reuse",
            overrides=[
                *agent,
                "reward=sparse",
                "algo.agent.lr=1e30",
                "total_steps=4000",
                "eval.episodes=0",
                "progress=false",
                "checkpoint.every=100000",
            ],
        )
    with pytest.raises(NonFiniteError, match=message) as err:
        train(cfg, tmp_path)
    assert "checkpointed" in str(err.value)
    saved = [
        p.name for p in (tmp_path / "checkpoints").iterdir() if p.name.startswith("checkpoint-")
    ]
    assert len(saved) == 1


def test_resume_can_extend_the_budget(tmp_path):
    common = [
        "task=navigation_train",
        "algo=dqn",
        "checkpoint.every=1600",
        "log_every=800",
        "eval.episodes=0",
        "progress=false",
    ]
    run("drs-learn", *common, "total_steps=3200", f"hydra.run.dir={tmp_path}")
    out = run("drs-learn", *common, "total_steps=4800", "resume=true", f"hydra.run.dir={tmp_path}")
    assert (
        "at env step 3200" in out.stdout and "keeping the saved replay capacity 3200" in out.stdout
    )
    steps = [int(r["step"]) for r in read_metrics(tmp_path)]
    assert steps == sorted(set(steps))
    assert steps[-1] == 4800  # the curve goes on past the old budget
    # a second extension: the checkpoints of the first one saved total_steps=4800 in their
    # config while the storage kept 3200 rows; the capacity is read from the storage
    out = run("drs-learn", *common, "total_steps=6400", "resume=true", f"hydra.run.dir={tmp_path}")
    assert "keeping the saved replay capacity 3200" in out.stdout
    assert [int(r["step"]) for r in read_metrics(tmp_path)][-1] == 6400
