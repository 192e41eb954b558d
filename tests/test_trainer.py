"""train()'s per-window timeit phases, and the overhead benchmark that reads them."""

from __future__ import annotations

import csv

import pytest
import torch
from hydra import compose, initialize_config_module
from repo_scripts import load_script

from torchrl_drs.trainer import PHASES, train

#: The phases train() must report (what benchmarks/bench_drs_overhead.py and users read).
EXPECTED = (
    "collect",
    "replay_extend",
    "stage_routing",
    "replay_sample",
    "agent_update",
    "disc_step",
    "eval",
    "logging",
)


@pytest.fixture(scope="module")
def rows(tmp_path_factory) -> list[dict[str, str]]:
    """A tiny DrS learning run (DQN on navigation, synthetic success demos): every phase runs."""
    run_dir = tmp_path_factory.mktemp("phases")
    demos = run_dir / "demos.pt"  # success states for the one head: it trains from the start
    torch.save({"next": {"observation": torch.randn(64, 13)}}, demos)
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(
            "learn",
            overrides=[
                "task=navigation_train",
                "algo=dqn",
                "reward=drs",
                f"demos={demos}",
                "total_steps=1600",
                "algo.collector.learning_starts=320",
                "log_every=320",
                "eval.every=800",
                "eval.episodes=2",
                "checkpoint.every=100000",
                "progress=false",
            ],
        )
    train(cfg, run_dir)
    with (run_dir / "metrics.csv").open() as f:
        return [r for r in csv.DictReader(f) if r.get("time/env_steps_per_s")]


def test_train_logs_every_timeit_phase_per_window(rows):
    assert set(EXPECTED) == set(PHASES)
    for phase in EXPECTED:
        values = [float(r[f"time/{phase}_s"]) for r in rows]
        assert all(v >= 0 for v in values), phase
        assert any(v > 0 for v in values), phase  # each phase ran in some window


def test_overhead_benchmark_reads_the_trainer_phases(rows):
    bench = load_script("benchmarks", "bench_drs_overhead")
    assert set(bench.PHASES) <= set(PHASES)
    ms = bench.phase_ms_per_round(rows, 0)
    assert set(ms) == set(bench.PHASES) and ms["agent_update"] > 0
    renamed = [{k: v for k, v in r.items() if k != "time/disc_step_s"} for r in rows]
    with pytest.raises(KeyError, match="disc_step"):
        bench.phase_ms_per_round(renamed, 0)


def _env_and_agent(cfg):
    """A 2-env env of ``cfg``'s task and a fresh agent for it, as train() builds them."""
    from torchrl_drs.agents import make_agent
    from torchrl_drs.builders import make_env, observation_dim

    env = make_env(cfg, 2, seed=0)
    agent = make_agent(
        cfg.algo, observation_dim(env), env.action_spec_unbatched, torch.device("cpu"), 1000
    )
    return env, agent


@pytest.mark.parametrize(
    ("task", "algo"), [("point_pick_place_train", "sac_cpu"), ("navigation_train", "dqn")]
)
def test_the_collector_acts_with_the_agents_own_policy(task, algo):
    """train() skips the collector's weight sync because the collector holds the agent's policy module."""
    from torchrl_drs.builders import make_collector

    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose("learn", overrides=[f"task={task}", f"algo={algo}", "reward=sparse"])
    env, agent = _env_and_agent(cfg)
    collector = make_collector(cfg, env, agent)
    try:
        assert collector.policy is agent.policy
        own = {id(p) for p in agent.policy.parameters()}
        assert own and all(id(p) in own for p in collector.policy.parameters())
    finally:
        collector.shutdown()
        env.close()


def test_the_collector_budgets_are_whole_batches_without_warnings():
    """A budget that is not a multiple of the batch collects the same whole batches, silently."""
    import warnings

    from torchrl_drs.builders import make_collector

    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(
            "learn",
            overrides=[
                "task=point_pick_place_train",
                "algo=sac_cpu",
                "reward=sparse",
                "total_steps=50",
                "algo.collector.train_every=16",
                "algo.collector.learning_starts=30",
            ],
        )
    env, agent = _env_and_agent(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        collector = make_collector(cfg, env, agent)
    try:
        # torchrl itself would stop at the first batch past 50 and act at random in the
        # batches that start before 30: 4 batches, the first 2 random
        assert (collector.total_frames, collector.init_random_frames) == (64, 32)
        assert sum(batch.numel() for batch in collector) == 64
    finally:
        collector.shutdown()
        env.close()


def test_the_overhead_benchmark_reads_drs_own_cost_from_its_phases():
    bench = load_script("benchmarks", "bench_drs_overhead")
    shared = {"ms/collect": 40.0, "ms/agent_update": 900.0, "ms/logging": 3.0}
    sparse = {**shared, "ms/replay_sample": 50.0, "ms/replay_extend": 10.0, "round_s": 1.0}
    sparse.update({"ms/stage_routing": 0.0, "ms/disc_step": 0.0})
    drs = {**sparse, "ms/agent_update": 1200.0, "ms/logging": 7.0, "round_s": 1.5}
    drs.update({"ms/replay_sample": 110.0, "ms/replay_extend": 12.0})
    drs.update({"ms/stage_routing": 4.0, "ms/disc_step": 84.0})
    own, ratio, log_ms = bench.own_phases([(drs, sparse)])
    # routing 4 + disc 84 + sample 60 + extend 2; the slower SAC update (shared code) is not DrS's
    assert own == [150.0] and log_ms == [4.0]
    assert ratio == [1000.0 / 1150.0]
