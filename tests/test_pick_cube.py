"""The pick_cube family's scripted demonstrator on real ManiSkill3 PickCube-v1 (CPU)."""

from __future__ import annotations

import json

from torchrl_drs.cli import demos
from torchrl_drs.demos import load_maniskill_demos
from torchrl_drs.envs import get_family


def test_drs_demos_pick_cube_writes_success_demos(tmp_path):
    # the command the GPU check runs (scripts/gpu_check.sh: --num 20), with fewer demos
    out = tmp_path / "demos" / "pick_cube.h5"
    demos(["pick_cube", "--num", "3", "--out", str(out)])
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["env_info"]["env_id"] == "PickCube-v1"
    assert "split" not in meta["env_info"]["env_kwargs"]  # PickCube-v1 takes no split keyword
    assert len(meta["episodes"]) == 3 and all(ep["success"] for ep in meta["episodes"])
    fam = get_family("pick_cube")
    td = load_maniskill_demos(out, dict(fam.indicators), success_key=fam.success_key)
    assert td["next", "observation"].shape[-1] == 44  # 42 state features + 2 indicators
    for ep in range(3):  # every demo goes through the stages in order and ends in success
        stage = td["next", "stage"][td["episode"] == ep].reshape(-1)
        assert bool((stage[1:] >= stage[:-1]).all()) and int(stage[-1]) == fam.n_stages
        assert bool(td["next", "success"][td["episode"] == ep][-1])


def test_a_trained_agent_demonstrates_on_the_observation_it_was_trained_on(tmp_path):
    """drs-demos --agent: a run's agent read back (load_agent) acts in the recorder as in training."""
    import gymnasium as gym
    import pytest
    import torch
    from hydra import compose, initialize_config_module
    from tensordict import TensorDict
    from torchrl.checkpoint import Checkpoint
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_drs.agents import load_agent
    from torchrl_drs.builders import make_env
    from torchrl_drs.demos import AgentDemonstrator
    from torchrl_drs.rundir import find_intact_checkpoint
    from torchrl_drs.stages import StageIndicatorTransform
    from torchrl_drs.trainer import train

    small = ["algo.agent.hidden=16", "algo.collector.num_envs=2", "algo.replay.batch_size=16"]
    steps = ["algo.collector.train_every=16", "algo.collector.learning_starts=16"]
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(
            "reuse",
            [
                "task=pick_cube",
                "reward=dense",
                "algo=sac_cpu",
                *small,
                *steps,
                "total_steps=64",
                "checkpoint.every=64",
                "log_every=64",
                "eval.episodes=0",
                "progress=false",
            ],
        )
    train(cfg, tmp_path / "run")

    agent, run_cfg = load_agent(tmp_path / "run")
    assert run_cfg.task.family == "pick_cube"
    stored = Checkpoint.read_component(find_intact_checkpoint(tmp_path / "run/checkpoints"), "loss")
    for k, v in agent.loss.state_dict().items():  # the trained networks, not a fresh init
        assert torch.equal(v, stored[k]), k

    # the recorder's observation (ManiSkill's get_obs + indicators) is the trainer's
    fam = get_family("pick_cube")
    env = make_env(run_cfg, 1, seed=7)
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        trainer_action = agent.policy(td.clone())["action"]
    env.close()
    raw = gym.make(fam.env_id, num_envs=1, obs_mode="state", control_mode=fam.control_mode)
    raw.reset(seed=7)  # ManiSkillEnv's first episode after seeding with 7 uses seed 7
    stages = StageIndicatorTransform(dict(fam.indicators), success_key=fam.success_key)
    action, phase = AgentDemonstrator(agent.policy, stages)(raw.unwrapped, 0)
    obs = stages(
        TensorDict(
            {"observation": raw.unwrapped.get_obs().float(), **raw.unwrapped.evaluate()}, [1]
        )
    )["observation"]
    raw.close()
    assert obs.shape == td["observation"].shape and torch.allclose(obs, td["observation"])
    assert torch.allclose(action, trainer_action) and phase == 0

    # a 64-step agent never succeeds: the recorder says so, naming the agent
    with pytest.raises(SystemExit) as err:
        demos(
            [
                "pick_cube",
                "--agent",
                str(tmp_path / "run"),
                "--num",
                "1",
                "--max-attempts",
                "1",
                "--out",
                str(tmp_path / "d.h5"),
            ]
        )
    assert err.value.code == 2 and not (tmp_path / "d.h5").exists()
    with pytest.raises(RuntimeError, match="by agent of .*run succeeded in 1 attempts"):
        fam.make_demos(1, tmp_path / "d.h5", agent=tmp_path / "run", max_attempts=1, verbose=False)
    with pytest.raises(ValueError, match="trained on task family 'pick_cube', not 'pick_place'"):
        get_family("pick_place").make_demos(1, tmp_path / "e.h5", agent=tmp_path / "run")
