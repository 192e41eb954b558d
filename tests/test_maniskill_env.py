"""ManiSkillEnv against real ManiSkill3 on the CPU (physx_cpu, lavapipe Vulkan), no mocks.

Terminal states are checked against the simulator itself: a raw ``gym.make`` env is
reset with the adapter's episode seed and replayed with the same actions, and the
adapter's ``("next", ...)`` at every done step must equal what the simulator computed
there, bit for bit; the root entries after it must equal a fresh reset.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest
import torch

from torchrl_drs.envs import ManiSkillEnv

MAX_STEPS = 10
INFO = {
    "PickCube-v1": {"success", "is_obj_placed", "is_robot_static", "is_grasped", "elapsed_steps"},
    "StackCube-v1": {
        "success",
        "is_cubeA_grasped",
        "is_cubeA_on_cubeB",
        "is_cubeA_static",
        "elapsed_steps",
    },
}


def _make(env_id: str, **kwargs) -> ManiSkillEnv:
    kwargs.setdefault("max_episode_steps", MAX_STEPS)
    return ManiSkillEnv(env_id, num_envs=2, seed=kwargs.pop("seed", 0), **kwargs)


@pytest.fixture(scope="module", params=sorted(INFO))
def env(request):
    e = _make(request.param)
    yield e
    e.close()


@pytest.fixture(scope="module")
def pick():
    e = _make("PickCube-v1")
    yield e
    e.close()


def _raw(env_id: str):
    import gymnasium as gym

    return gym.make(
        env_id,
        obs_mode="state",
        reward_mode="sparse",
        render_backend="none",
        sim_backend="physx_cpu",
        max_episode_steps=MAX_STEPS,
    )


def _walk(env: ManiSkillEnv, steps: int, seed: int = 0):
    """step_and_maybe_reset loop; returns the stacked steps and each step's episode seeds."""
    g = torch.Generator().manual_seed(seed)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    td = env.reset()
    out, seeds = [], []
    for _ in range(steps):
        seeds.append(env.episode_seeds)
        td.set("action", low + (high - low) * torch.rand(low.shape, generator=g))
        data, td = env.step_and_maybe_reset(td)
        out.append(data.clone())
    return torch.stack(out, 1), torch.stack(seeds, 1), td


def test_specs_keys_dtypes(env):
    from torchrl.envs.utils import check_env_specs

    check_env_specs(env)
    expected = INFO[env.env_id]
    reset = env.reset()
    data = env.rollout(3)
    for k in expected:
        assert k in reset.keys(), k  # stage indicators can read them at reset
        value = data["next", k]
        assert value.shape == (2, 3)
        assert value.dtype == (torch.int32 if k == "elapsed_steps" else torch.bool)
        assert env.observation_spec[k].is_in(reset[k])
    assert data["next", "observation"].dtype == torch.float32
    assert data["next", "reward"].shape == (2, 3, 1)
    assert data["next", "reward"].dtype == torch.float32  # ManiSkill's sparse reward is bool
    for k in ("done", "terminated", "truncated"):
        assert data["next", k].shape == (2, 3, 1) and data["next", k].dtype == torch.bool
    assert data["next", "elapsed_steps"][0].tolist() == [1, 2, 3]


def test_terminal_observations_match_the_simulator(env):
    """Across truncations at MAX_STEPS: final next-states and reset root states, bit-exact."""
    steps = 2 * MAX_STEPS + 3
    data, seeds, _ = _walk(env, steps)
    done = data["next", "done"].squeeze(-1)
    assert done.sum(1).tolist() == [2, 2]
    assert data["next", "truncated"].squeeze(-1)[:, MAX_STEPS - 1].all()
    assert torch.equal(data["next", "done"], data["next", "terminated"] | data["next", "truncated"])
    raw = _raw(env.env_id)
    keys = ["observation", *INFO[env.env_id]]
    for i in range(2):
        t = 0
        while t < steps:
            obs, info = raw.reset(seed=int(seeds[i, t]))
            assert torch.equal(data[i, t]["observation"], obs[0])  # the reset state
            for k in INFO[env.env_id]:
                assert torch.equal(data[i, t][k], info[k][0]), k
            while t < steps:
                obs, reward, terminated, truncated, info = raw.step(data[i, t]["action"][None])
                sim = {"observation": obs[0], **{k: info[k][0] for k in INFO[env.env_id]}}
                for k in keys:  # the simulator's own state, including at the done step
                    assert torch.equal(data[i, t]["next", k], sim[k]), (i, t, k)
                assert bool(data[i, t]["next", "reward"]) == bool(reward[0])
                assert bool(data[i, t]["next", "truncated"]) == bool(truncated[0])
                assert bool(data[i, t]["next", "terminated"]) == bool(terminated[0])
                t += 1
                if bool(terminated[0] | truncated[0]):
                    if t < steps:  # the next root is the reset one, not the final one
                        assert not torch.equal(
                            data[i, t]["observation"], data[i, t - 1]["next", "observation"]
                        )
                        assert int(data[i, t]["elapsed_steps"]) == 0
                    break
    raw.close()


def test_success_terminates_one_env_and_resets_only_it(pick):
    """A real success (goal moved onto the cube, robot still): terminated, partial reset."""
    td = pick.reset()
    base0 = pick._subs[0].base
    base0.goal_site.set_pose(base0.cube.pose)  # PickCube: success = placed & robot static
    td.set("action", torch.zeros(2, 8))
    td = pick.step(td)
    nxt = td["next"]
    assert nxt["success"].tolist() == [True, False]
    assert nxt["terminated"].squeeze(-1).tolist() == [True, False]
    assert nxt["done"].squeeze(-1).tolist() == [True, False]
    assert not nxt["truncated"].any()
    assert nxt["reward"].squeeze(-1).tolist() == [1.0, 0.0]
    # ("next", ...) is the simulator's final state of env 0, not a reset one
    assert torch.equal(nxt["observation"][0], base0.get_obs()[0])
    seeds_before = pick.episode_seeds
    root = pick.step_mdp(td)
    root = pick.maybe_reset(root)
    assert pick.episode_seeds[0] != seeds_before[0] and pick.episode_seeds[1] == seeds_before[1]
    assert torch.equal(root["observation"][0], base0.get_obs()[0])  # the reset state
    assert not torch.equal(root["observation"][0], nxt["observation"][0])
    assert root["elapsed_steps"].tolist() == [0, 1]  # env 1 goes on
    assert torch.equal(root["observation"][1], nxt["observation"][1])
    assert not root["success"][0] and not root["done"].any()


def test_seed_reproducibility(pick):
    pick.set_seed(7)
    a, seeds_a, _ = _walk(pick, MAX_STEPS + 2, seed=1)
    pick.set_seed(7)
    b, seeds_b, _ = _walk(pick, MAX_STEPS + 2, seed=1)
    assert torch.equal(seeds_a, seeds_b)
    assert seeds_a[:, 0].tolist() == [7, 8]  # env i's first episode: seed + i
    assert (a == b).all()
    # each env has its own stream: different initial states within the batch
    assert not torch.equal(a[0, 0]["observation"], a[1, 0]["observation"])
    pick.set_seed(8)
    c, _, _ = _walk(pick, 2, seed=1)
    assert not torch.equal(c[0, 0]["observation"], a[0, 0]["observation"])
    # an env built with the seed reproduces the same episodes
    other = _make("PickCube-v1", seed=7)
    d, seeds_d, _ = _walk(other, MAX_STEPS + 2, seed=1)
    other.close()
    assert torch.equal(seeds_d, seeds_a) and (d == a).all()


def test_collector_and_stage_transforms(pick):
    from torchrl.collectors import Collector
    from torchrl.envs import TransformedEnv
    from torchrl.envs.utils import check_env_specs

    from torchrl_drs import StageDiscriminator, StageIndicatorTransform, StageRewardTransform

    env = TransformedEnv(
        pick, StageIndicatorTransform({"grasped": "is_grasped", "placed": "is_obj_placed"})
    )
    disc = StageDiscriminator(obs_dim=42 + 2, n_stages=3)
    env.append_transform(StageRewardTransform(disc))
    check_env_specs(env)
    reset = env.reset()
    assert reset["observation"].shape == (2, 44) and reset["stage"].shape == (2, 1)

    collector = Collector(env, policy=None, frames_per_batch=2 * 12, total_frames=2 * 24)
    batches = []
    for batch in collector:
        batches.append(batch.clone())
    collector.shutdown(close_env=False)
    data = torch.cat(batches, 1)
    assert data.shape == (2, 24)
    assert data["next", "reward"].shape == (2, 24, 1)
    assert (data["next", "reward"] <= -1.0).all() and (data["next", "reward"] > -2.2).all()
    done = data["next", "done"].squeeze(-1)
    assert done[:, MAX_STEPS - 1].all() and done.sum().item() == 4
    t = MAX_STEPS  # after the done step: reset root state, not the final next state
    assert not torch.equal(data[:, t]["observation"], data[:, t - 1]["next", "observation"])
    assert (data[:, t]["elapsed_steps"] == 0).all()
    assert torch.equal(
        data[:, 1:]["observation"][~done[:, :-1]],
        data[:, :-1]["next", "observation"][~done[:, :-1]],
    )


def test_dense_rewards_and_single_env():
    dense = ManiSkillEnv("PickCube-v1", reward_mode="dense", seed=0, max_episode_steps=3)
    norm = ManiSkillEnv("PickCube-v1", reward_mode="normalized_dense", seed=0, max_episode_steps=3)
    try:
        assert dense.batch_size == (1,)
        r_dense = dense.rollout(3)["next", "reward"]
        r_norm = norm.rollout(3)["next", "reward"]
        assert r_dense.dtype == torch.float32 and r_dense.shape == (1, 3, 1)
        assert not torch.isin(r_dense, torch.tensor([0.0, 1.0])).all()
        assert (r_norm >= 0).all() and (r_norm <= 1).all()
    finally:
        dense.close()
        norm.close()


def test_video_of_env0(tmp_path):
    import imageio.v3 as iio

    env = ManiSkillEnv(
        "PickCube-v1",
        num_envs=2,
        seed=0,
        max_episode_steps=3,
        record_video=tmp_path / "videos",
        human_render_camera_configs=dict(width=64, height=64),
    )
    env.rollout(5, break_when_any_done=False)  # one episode of 3 steps, then 2 more
    assert [p.name for p in env.video_paths] == ["episode_0000.mp4"]
    env.close()  # writes the unfinished second episode
    paths = sorted((tmp_path / "videos").iterdir())
    assert [p.name for p in paths] == ["episode_0000.mp4", "episode_0001.mp4"]
    frames = iio.imread(paths[0], plugin="FFMPEG")
    assert frames.shape == (4, 64, 64, 3)  # reset frame + 3 steps
    assert frames.std() > 0
    assert iio.imread(paths[1], plugin="FFMPEG").shape[0] == 3


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        (dict(env_id="PickCub-v1"), ValueError, r"Unknown ManiSkill3 env id.*'PickCube-v1'"),
        (dict(env_id="CartPole-v1"), ValueError, r"not a ManiSkill3 one: use torchrl.envs.GymEnv"),
        (
            dict(control_mode="pd_bogus"),
            ValueError,
            r"'pd_bogus' is not a control mode.*pd_ee_delta_pos",
        ),
        (
            dict(num_envs=2, sim_backend="physx_cuda"),
            RuntimeError,
            r"needs CUDA.*sim_backend='physx_cpu'",
        ),
        (
            dict(num_envs=2, sim_backend="physx_cuda", reconfiguration_freq=1),
            ValueError,
            r"reconfiguration_freq=1 cannot work.*sim_backend='physx_cpu'",
        ),
        (dict(num_envs=2, render_mode="human"), ValueError, r"one viewer per env"),
        (dict(num_envs=0), ValueError, r"num_envs must be an int >= 1"),
        (dict(sim_backend="tpu"), ValueError, r"Unknown sim_backend 'tpu'"),
        (dict(reward_mode="shaped"), ValueError, r"reward_mode must be one of"),
        (dict(env_id="PickSingleYCB-v1"), FileNotFoundError, r"download_asset PickSingleYCB-v1"),
    ],
)
def test_clear_errors(kwargs, error, match):
    env_id = kwargs.pop("env_id", "PickCube-v1")
    with pytest.raises(error, match=match):
        ManiSkillEnv(env_id, **kwargs)


def test_no_vulkan_and_asset_prompt_in_a_fresh_process(tmp_path):
    """In a fresh process (Vulkan failures are final for a process) whose stdin is an
    open pipe nobody writes to: a missing asset is an error, even past our pre-check
    (ManiSkill's own prompt is refused, never read), and no Vulkan is a clear error."""
    script = textwrap.dedent(
        """
        import pytest
        from torchrl_drs.envs import ManiSkillEnv
        from torchrl_drs.envs.maniskill.env import _import_maniskill, _make_one

        _import_maniskill()
        with pytest.raises(FileNotFoundError, match="download_asset PickSingleYCB-v1"):
            _make_one("PickSingleYCB-v1", None, dict(render_backend="none"))
        with pytest.raises(RuntimeError, match=r"(?s)Vulkan.*Fix:.*install_vulkan.sh"):
            ManiSkillEnv("PickCube-v1")
        print("OK")
        """
    )
    env = dict(os.environ, VK_ICD_FILENAMES=str(tmp_path / "missing_icd.json"))
    env.pop("VK_DRIVER_FILES", None)
    env["TORCHRL_DRS_VULKAN_DIR"] = str(tmp_path / "no_vulkan_here")
    proc = subprocess.run(
        [sys.executable, "-c", script],
        stdin=subprocess.PIPE,  # open, never written: a prompt would block until timeout
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 0 and proc.stdout.strip().endswith("OK"), proc.stdout + proc.stderr


def test_auto_sim_backend_follows_the_device(monkeypatch):
    from torchrl_drs.envs.maniskill.env import _resolve_sim_backend

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert _resolve_sim_backend("auto", 16, "cpu") == ("physx_cpu", False)
    assert _resolve_sim_backend("auto", 1, "cuda") == ("physx_cuda", True)
    assert _resolve_sim_backend("auto", 16, "cuda:1") == ("physx_cuda:1", True)
    assert _resolve_sim_backend("auto", 16, None) == ("physx_cuda", True)  # no device: as before
    assert _resolve_sim_backend("physx_cpu", 16, "cuda") == ("physx_cpu", False)  # explicit wins
    env = ManiSkillEnv("PickCube-v1", 2, device="cpu", reconfiguration_freq=4, seed=0)
    assert env.sim_backend == "physx_cpu"
    env.close()


def test_a_closed_env_says_who_closed_it_and_how_to_keep_it_open():
    from torchrl.collectors import Collector

    env = ManiSkillEnv("PickCube-v1", 2, seed=0)
    for _ in Collector(env, None, frames_per_batch=4, total_frames=8):
        pass
    with pytest.raises(RuntimeError, match=r"is closed by collectors/.*total_frames=-1"):
        env.rollout(3)
    # the fix the message gives keeps the env usable
    env = ManiSkillEnv("PickCube-v1", 2, seed=0)
    collector = Collector(env, None, frames_per_batch=4, total_frames=-1)
    for i, _ in enumerate(collector):
        if i == 1:
            break
    collector.shutdown(close_env=False)
    assert env.rollout(3)["next", "observation"].shape[:2] == (2, 3)
    env.close()
