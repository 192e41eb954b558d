"""reward=gail_stages (appendix E.2): the agent-vs-demo discriminator, its artifact, its reward, its errors."""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from torchrl_drs import StageDiscriminator, StageIndicatorTransform, load_reward, save_reward
from torchrl_drs.builders import make_env, make_replay_buffer, make_reward, make_reward_learning
from torchrl_drs.config import ConfigError, validate_config
from torchrl_drs.envs.toy.point_pick_place import FAMILY, PointPickPlaceEnv, make_demos
from torchrl_drs.gail import GAILDiscriminator, GAILStageRewardTransform, gail_stage_reward
from torchrl_drs.reward import stage_reward
from torchrl_drs.trainer import train

TINY = [
    "algo=sac_cpu",
    "algo.collector.num_envs=32",
    "algo.collector.train_every=64",
    "algo.collector.learning_starts=512",
    "algo.replay.batch_size=64",
    "reward=gail_stages",
    "reward.disc.batch_size=128",
    "reward.disc.lr=3e-3",  # a tiny budget: a faster discriminator than the default 3e-4
    "log_every=512",
    "eval.episodes=0",
    "checkpoint.every=100000",
    "progress=false",
]


def _cfg(phase: str, *overrides: str):
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return compose(phase, overrides=[*TINY, *overrides])


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _random_states(n_envs: int, steps: int, seed: int) -> torch.Tensor:
    """Next states of random-action episodes on the train variant (the agent before it learns)."""
    env = TransformedEnv(
        PointPickPlaceEnv(n_envs, variant="train", seed=seed),
        StageIndicatorTransform(dict(FAMILY.indicators), success_key=FAMILY.success_key),
    )
    torch.manual_seed(seed)
    return env.rollout(steps, break_when_any_done=False)["next", "observation"].reshape(-1, 12)


@pytest.fixture(scope="module")
def learned(tmp_path_factory) -> tuple[Path, Path]:
    """A tiny real learning run on the point pick-and-place train variant, with 20 scripted demos."""
    root = tmp_path_factory.mktemp("gail")
    demos = root / "demos.pt"
    torch.save(make_demos(20, variant="train", seed=0).to_dict(), demos)
    train(_cfg("learn", "task=point_pick_place_train", f"demos={demos}", "total_steps=4096"), root)
    return root, demos


def test_discriminator_learns_to_separate_demo_from_agent_states(learned):
    run, _ = learned
    disc, meta = load_reward(run / "reward.pt")
    assert isinstance(disc, GAILDiscriminator) and bool(disc.trained.all())
    assert meta["formulation"] == "gail_stages" and meta["weight"] == pytest.approx(0.1)
    # held out: demos of other episodes (seed 1) vs random-action states (another env seed)
    demo = make_demos(20, variant="train", seed=1)["next", "observation"]
    agent = _random_states(64, 50, seed=3)

    def accuracy(d: GAILDiscriminator) -> float:
        with torch.no_grad():
            return 0.5 * (
                float((d.logits(demo) > 0).float().mean())
                + float((d.logits(agent) < 0).float().mean())
            )

    torch.manual_seed(0)
    untrained = GAILDiscriminator(12, 3)
    acc, acc0 = accuracy(disc), accuracy(untrained)
    print(
        f"\n[gail] held-out accuracy, demo vs random states: trained {acc:.3f}, untrained {acc0:.3f}"
    )
    assert acc > 0.7 and acc > acc0 + 0.2  # demo and agent episodes share their start states
    with (run / "metrics.csv").open() as f:
        accs = [float(r["gail/accuracy"]) for r in csv.DictReader(f) if r.get("gail/accuracy")]
    assert len(accs) >= 5 and accs[-1] > accs[0]  # it learned during the run, per window


def test_artifact_round_trips_and_reuse_uses_it_frozen(learned, tmp_path):
    run, _ = learned
    artifact = run / "reward.pt"
    disc, meta = load_reward(artifact)
    copy = save_reward(
        tmp_path / "copy.pt", disc, **{k: meta[k] for k in ("formulation", "weight")}
    )
    disc2, _ = load_reward(copy)
    obs = torch.randn(32, 12)
    assert torch.equal(disc.logits(obs), disc2.logits(obs))
    assert torch.equal(disc.trained, disc2.trained) and disc2.n_stages == 3

    before = _sha(artifact)
    cfg = _cfg("reuse", "task=point_pick_place_test", f"reward.checkpoint={artifact}")
    env = make_env(cfg, 2, seed=0)
    reused = make_reward(cfg, env, torch.device("cpu"))
    assert isinstance(reused, GAILDiscriminator) and bool(reused.done.all())
    assert not any(p.requires_grad for p in reused.parameters())
    assert torch.equal(reused.logits(obs), disc.logits(obs))
    assert make_reward_learning(cfg, reused, torch.device("cpu")) is None
    rb = make_replay_buffer(cfg, reused, torch.device("cpu"))
    assert isinstance(rb.transform[0], GAILStageRewardTransform)
    assert rb.transform[0].discriminator is reused and rb.transform[0].weight == 0.1
    # a real reuse run with agent updates: the artifact is untouched, no new reward is written
    out = tmp_path / "reuse"
    train(_cfg("reuse", "task=point_pick_place_test", f"reward.checkpoint={artifact}",
               "total_steps=1024"), out)  # fmt: skip
    assert _sha(artifact) == before and not (out / "reward.pt").exists()
    with (out / "metrics.csv").open() as f:
        sampled = [float(r["train/sampled_reward"]) for r in csv.DictReader(f) if r.get("train/sampled_reward")]  # fmt: skip
    assert sampled and all(s >= 0 for s in sampled)  # k + w * softplus >= 0


def test_combined_reward_is_semi_sparse_plus_weighted_gail(learned):
    run, _ = learned
    disc, _ = load_reward(run / "reward.pt")
    demos = make_demos(4, variant="train", seed=2)
    batch = TensorDict(
        next=TensorDict(
            observation=demos["next", "observation"],
            stage=demos["next", "stage"],
            reward=torch.zeros(demos.shape[0], 1),
        ),
        batch_size=demos.shape,
    )
    stage = demos["next", "stage"]
    assert set(stage.unique().tolist()) == {0, 1, 2, 3}  # every stage in the batch
    w = 0.25
    with torch.no_grad():  # -log(1 - sigmoid(x)) written out independently of gail_reward
        gail = -torch.log1p(-torch.sigmoid(disc.logits(batch["next", "observation"]).double()))
    semi = stage_reward(
        StageDiscriminator(12, 3), batch["next", "observation"], stage, "semi_sparse"
    )
    expected = semi.double() + w * gail
    got = GAILStageRewardTransform(disc, weight=w)(batch.clone())["next", "reward"]
    assert got.shape == (demos.shape[0], 1) and got.dtype == torch.float32
    torch.testing.assert_close(got.double(), expected, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(gail_stage_reward(disc, batch["next", "observation"], stage, w), got)
    assert not torch.allclose(got, semi)  # the GAIL term is not zero on these states


def test_bad_configs_give_clear_errors(learned, tmp_path):
    run, demos = learned
    cfg = _cfg("reuse", "task=point_pick_place_test")
    with pytest.raises(ConfigError, match="reward.checkpoint.*a reward.pt written by drs-learn"):
        validate_config(cfg)
    with pytest.raises(ConfigError, match="'demos'.*positives"):
        validate_config(_cfg("learn", "task=point_pick_place_train"))
    with pytest.raises(ConfigError, match="reward.weight.*>= 0.*got -1"):
        validate_config(_cfg("learn", "task=point_pick_place_train", f"demos={demos}", "reward.weight=-1"))  # fmt: skip
    with pytest.raises(ConfigError, match="reward.one_stage"):
        validate_config(_cfg("learn", "task=point_pick_place_train", f"demos={demos}", "reward.one_stage=true"))  # fmt: skip
    # a DrS artifact as gail_stages, and the GAIL artifact as drs (even with the mismatch allowed)
    drs = save_reward(tmp_path / "drs.pt", StageDiscriminator(12, 3), formulation="drs",
                      indicator_names=["grasped", "placed"], task_family="point_pick_place")  # fmt: skip
    env = make_env(cfg, 1, seed=0)
    cfg.reward.checkpoint = str(drs)
    with pytest.raises(ConfigError, match="reward.formulation.*expected 'drs'.*got 'gail_stages'"):
        make_reward(cfg, env, torch.device("cpu"))
    drs_cfg = _cfg("reuse", "task=point_pick_place_test", "reward=drs",
                   f"reward.checkpoint={run / 'reward.pt'}", "reward.allow_formulation_mismatch=true")  # fmt: skip
    with pytest.raises(ConfigError, match="expected 'gail_stages'.*got 'drs'.*different models"):
        make_reward(drs_cfg, env, torch.device("cpu"))
    # the same checks as DrS: a one-stage env (no indicators) does not fit a K=3 reward
    cfg.reward.checkpoint = str(run / "reward.pt")
    cfg.reward.one_stage = True
    with pytest.raises(Exception, match="Observation size mismatch"):
        make_reward(cfg, make_env(cfg, 1, seed=0), torch.device("cpu"))


def test_ablation_sweep_learns_reuses_and_reports(tmp_path):
    """drs-compare experiment=point_ablations end to end at a tiny budget (one seed)."""
    from test_compare import drs_compare

    drs_compare(
        "experiment=point_ablations",
        *("learn.steps=2048", "reuse.steps=1024", "eval.every=1024", "eval.episodes=4"),
        *("log_every=1024", "demos.count=4", "rewards=gail_stages,one_stage,sparse", "seed=0"),
        *("inspect_episodes=4", "hydra.launcher.n_jobs=1", f"hydra.sweep.dir={tmp_path}"),
    )
    results = (tmp_path / "results.md").read_text()
    for name in ("gail_stages", "one_stage", "sparse"):
        assert f"| {name} | " in results, name
    assert "gail_stages vs sparse" in results
    _, meta = load_reward(tmp_path / "one_stage-seed0" / "learn" / "reward.pt")
    assert meta["n_stages"] == 1 and meta["indicator_names"] == []  # read the 10-column demos
    _, meta = load_reward(tmp_path / "gail_stages-seed0" / "learn" / "reward.pt")
    assert meta["n_stages"] == 3 and meta["formulation"] == "gail_stages"
    assert (tmp_path / "gail_stages-seed0" / "reuse-test" / "done.json").is_file()
