"""``drs-inspect`` end to end on the point pick-and-place family (tiny budgets)."""

from __future__ import annotations

import csv

import pytest
import torch

from torchrl_drs import RewardCompatibilityError, StageDiscriminator, load_reward, save_reward
from torchrl_drs.cli import demos as demos_cmd
from torchrl_drs.cli import inspect_reward
from torchrl_drs.inspection import agent_policy, inspect_artifact

TASK = "point_pick_place_train"
META = {"indicator_names": ["grasped", "placed"], "task_family": "point_pick_place"}


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "demos.pt"
    demos_cmd(["point_pick_place", "--num", "20", "--out", str(path)])
    return path


@pytest.fixture(scope="module")
def learned(tmp_path_factory, demo_file):
    """A reward from a tiny drs-learn run (25-step episodes: the heads get to train)."""
    from hydra import compose, initialize_config_module

    from torchrl_drs.trainer import train

    run = tmp_path_factory.mktemp("learn")
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(
            "learn",
            overrides=[
                f"task={TASK}",
                "algo=sac_cpu",
                "total_steps=4096",
                "algo.collector.learning_starts=1024",
                "log_every=2048",
                "eval.episodes=0",
                "checkpoint.every=4096",
                f"demos={demo_file}",
                "progress=false",
                "task.env.max_steps=25",
            ],
        )
    train(cfg, run)
    return run / "reward.pt"


def _artifact(path, bias2: float | None = None, obs_dim: int = 12, **meta) -> str:
    torch.manual_seed(0)
    disc = StageDiscriminator(obs_dim, 3)
    if bias2 is not None:
        state = disc.state_dict()
        state["bias2"][0] = bias2
        disc.load_state_dict(state)
    save_reward(path, disc.mark_all_trained(), **{**META, **meta})
    return str(path)


def _table_rows(md: str) -> list[str]:
    lines = [line for line in md.splitlines() if line.startswith("| ")]
    return lines[1:]  # below the header (the |---| line does not start with "| ")


def test_drs_inspect_on_a_learned_reward(learned, demo_file, capsys):
    disc, meta = load_reward(learned)
    assert meta["task_family"] == "point_pick_place" and disc.trained.any()
    inspect_reward(
        [str(learned), "--task", TASK, "--demos", str(demo_file), "--episodes", "4"]
        + ["--first-states", "32"]
    )
    printed = capsys.readouterr().out
    out = learned.parent / "inspect"  # the default: beside the artifact
    assert (out / "reward.png").stat().st_size > 5000
    md = (out / "inspect.md").read_text()
    rows = _table_rows(md)
    assert len(rows) == 3  # K heads
    assert [r.split(" | ")[1] for r in rows] == ["grasped", "placed", "success"]
    assert "Reward rises along the demos" in md and "First-state separability" in md
    assert "| head | towards |" in printed


def test_inspect_along_a_trained_agents_greedy_episodes(learned, capsys):
    from torchrl_drs.builders import make_env
    from torchrl_drs.inspection import compose_task_config

    run = learned.parent  # the tiny learning run: its agent checkpointed at 4096 steps
    env = make_env(compose_task_config(TASK), 4, seed=0)
    try:
        act = agent_policy(run, family="point_pick_place")(env)
        td = env.reset()
        first, again = act(td.clone())["action"], act(td.clone())["action"]
    finally:
        env.close()
    assert torch.equal(first, again)  # greedy: the same action for the same state
    assert first.abs().max() <= 1.0 and first.std() > 0  # an actor's output, not a constant
    with pytest.raises(ValueError, match="trained on task family 'point_pick_place', not 'nav"):
        agent_policy(run, family="navigation")

    report = inspect_artifact(learned, TASK, policy=str(run), episodes=4, out=run / "agent_out")
    printed = capsys.readouterr().out
    assert f"4 agent {run.name}-policy episodes" in printed
    assert report.rises_policy_within.shape == (3,) and report.policy_reached.shape == (3,)
    reached = report.policy_reached.tolist()
    assert reached == sorted(reached, reverse=True)  # past stage k+1 implies past stage k
    assert all(0.0 <= x <= 1.0 for x in reached)
    header = report.markdown.read_text().split("| head |")[1].splitlines()[0]
    assert "policy rising in stage k" in header and "policy episodes past k" in header


def test_warning_for_a_saturated_head_and_none_for_a_fresh_one(tmp_path, demo_file, capsys):
    saturated = _artifact(tmp_path / "sat" / "reward.pt", bias2=-50.0)
    report = inspect_artifact(saturated, TASK, episodes=4, out=tmp_path / "sat_out")
    printed = capsys.readouterr().out
    assert report.saturation_policy[0] == 1.0
    warning = [line for line in printed.splitlines() if line.startswith("WARNING: head 0 ")]
    assert len(warning) == 1, printed
    assert "at its floor on 100% of the random policy's states" in warning[0]
    assert "gives no gradient there (flat at -2.111)" in warning[0]
    assert warning[0] in (tmp_path / "sat_out" / "inspect.md").read_text()
    assert (tmp_path / "sat_out" / "reward.png").is_file()

    fresh = _artifact(tmp_path / "fresh" / "reward.pt")  # marked trained, logits near 0
    report = inspect_artifact(fresh, TASK, demos=demo_file, episodes=4, first_states=8)
    printed = capsys.readouterr().out
    assert "WARNING: head" not in printed and not any("head" in w for w in report.warnings)
    assert report.saturation_policy[0] == 0.0 and report.saturation_demos.nan_to_num().max() == 0.0
    assert len(_table_rows(report.markdown.read_text())) == 3
    assert report.separability_rows == (20, 8)


def test_a_task_of_another_layout_or_family_is_refused(tmp_path, capsys):
    wrong_dim = _artifact(tmp_path / "a.pt", obs_dim=7)
    with pytest.raises(RewardCompatibilityError, match="Observation size mismatch"):
        inspect_artifact(wrong_dim, TASK, episodes=2, out=tmp_path / "o")
    with pytest.raises(SystemExit) as err:
        inspect_reward([wrong_dim, "--task", TASK, "--episodes", "2"])
    assert err.value.code == 2
    assert "the reward was trained on 7 features, the env gives 12" in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:
        inspect_reward([wrong_dim, "--task", TASK, "--policy", str(tmp_path / "no_such_run")])
    assert err.value.code == 2
    assert "policy: expected one of ['random'] or a drs-learn" in capsys.readouterr().err
    other = _artifact(tmp_path / "b.pt", task_family="navigation")
    with pytest.raises(RewardCompatibilityError, match="navigation_test, navigation_train"):
        inspect_artifact(other, TASK, episodes=2, out=tmp_path / "o")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("saturated", [True, False])
def test_a_reuse_run_logs_its_frozen_heads_saturation_and_warns_on_a_flat_one(
    tmp_path, capsys, saturated
):
    from hydra import compose, initialize_config_module
    from tiny_point import TINY

    from torchrl_drs.trainer import train

    artifact = _artifact(tmp_path / "reward.pt", bias2=-50.0 if saturated else None)
    reuse_task = [o.replace("_train", "_test") if o.startswith("task=") else o for o in TINY]
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(
            "reuse",
            [*reuse_task, "total_steps=1024", "reward=drs", f"reward.checkpoint={artifact}"],
        )
    train(cfg, tmp_path / "run")
    with open(tmp_path / "run" / "metrics.csv") as f:
        rows = [r for r in csv.DictReader(f) if r.get("reward/saturated_head0")]
    assert rows, "no reward/saturated_head0 column in a reuse run's metrics"
    head0 = [float(r["reward/saturated_head0"]) for r in rows]
    err = capsys.readouterr().err
    if saturated:  # bias -50: tanh(D_0) = -1 on every state
        assert head0 == [1.0] * len(rows)
        assert "warning: frozen reward head 0 is saturated" in err
    else:  # a fresh head: logits near 0, nowhere at the floor
        assert max(head0) < 0.5
        assert "is saturated" not in err


def _recipe(name: str):
    """A module of ``recipes/`` (not a package), its doctests run."""
    import doctest

    from repo_scripts import load_script

    module = load_script("recipes", name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 5 and result.failed == 0
    return module


def test_head_progress_recipe(tmp_path, capsys):
    """``recipes/head_progress.py``: its doctests pass and it refuses another family's reward."""
    module = _recipe("head_progress")
    assert module.spearman(torch.arange(5.0), -torch.arange(5.0)) == pytest.approx(-1.0)
    with pytest.raises(SystemExit) as err:
        module.main([_artifact(tmp_path / "point.pt")])
    assert err.value.code == 2
    assert "task family is 'point_pick_place', not 'pick_place'" in capsys.readouterr().err


def test_retrain_heads_recipe():
    """``recipes/retrain_heads.py``: the two ways to pick a head's success rows, and a head trained."""
    module = _recipe("retrain_heads")
    torch.manual_seed(0)
    # B_0..B_3 of a K=3 family; features: [x, grasped, placed]; x tells the sides apart
    b0 = torch.cat([torch.randn(50, 1) - 2.0, torch.zeros(50, 2)], 1)
    b1 = torch.cat([torch.randn(40, 1) + 2.0, (torch.arange(40) >= 10).float()[:, None]], 1)
    b1 = torch.cat([b1, torch.zeros(40, 1)], 1)
    b3 = torch.cat([torch.randn(30, 1) + 2.0, torch.ones(30, 2)], 1)
    rows = [b0, b1, torch.zeros(0, 3), b3]
    pos, neg = module.head_data(rows, 0)
    assert (pos.shape[0], neg.shape[0]) == (70, 50)
    pos, neg = module.head_data(rows, 0, "next_stage")
    assert pos.shape[0] == 60 and bool((pos[:, 1] == 1).all())  # B_1's 10 stage-0 rows left out
    pos1, neg1 = module.head_data(rows, 1, "next_stage")
    assert (pos1.shape[0], neg1.shape[0]) == (30, 90)  # placed rows / B_0 + B_1
    with pytest.raises(ValueError, match="needs head k < K - 1 = 2"):
        module.head_data(rows, 2, "next_stage")
    disc = StageDiscriminator(3, 3)
    acc = module.train_head(disc, 0, pos, neg, steps=300, mask=[1, 2], batch=64)
    assert acc > 0.9  # from the feature x alone: the indicators were zeroed
    flagged = torch.tensor([[2.0, 0.0, 0.0], [2.0, 1.0, 1.0]])
    with torch.no_grad():
        state = disc.state_dict()
        state["weight1"][0][:, [1, 2]] = 0.0
        disc.load_state_dict(state)
        logits = disc.logits(flagged)[:, 0]
    assert torch.equal(logits[0], logits[1])  # masked features have no say
