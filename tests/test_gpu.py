"""Checks that need an NVIDIA GPU: ManiSkill3's GPU simulation (``physx_cuda``) behind the adapter.

Every test here is marked ``gpu`` and skips, with its reason, where
``torch.cuda.is_available()`` is False, so the default suite only collects them.
Run them with ``.venv/bin/python -m pytest -m gpu -q tests/test_gpu.py``
(``scripts/gpu_check.sh`` does, with the benchmarks and a learning run). They were
written against the ManiSkill 3.0.1 sources without a GPU: this project has not yet
run them on one. Their logic is exercised on the CPU simulator by the ``slow`` twin
at the end (one scene, ``physx_cpu``).

- terminal states: the adapter against ManiSkill's own ``ManiSkillVectorEnv``
  (``mani_skill.vector.wrappers.gymnasium``) over the same GPU env, same seeds and
  actions: the adapter's ``("next", "observation")`` at the truncation step equals the
  vector env's ``info["final_observation"]``, and its next root observation equals the
  vector env's reset observation for the adapter's episode seeds (see
  :func:`_check_terminal_states` for why the seeds are passed);
- partial resets (a ``"_reset"`` mask, ``reset(options={"env_idx": ...})`` on the GPU)
  of every ManiSkill family's task config through the trainer's ``make_env``;
- a tiny ``drs-learn task=pick_cube device=cuda`` run with checkpoints, then
  ``resume=true`` with a larger budget.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

needs_cuda = pytest.mark.skipif(
    not torch.cuda.is_available(),
    reason="needs an NVIDIA GPU: torch.cuda.is_available() is False (a CPU-only torch, or no GPU)",
)
#: The only algo.* overrides of this file (the algo group's keys may be regrouped):
#: a small, fast SAC for the resume run.
ALGO_OVERRIDES = [
    "algo.collector.num_envs=16",
    "algo.collector.train_every=64",
    "algo.replay.batch_size=256",
    "algo.collector.learning_starts=512",
]

#: The ManiSkill families' task configs (the pure-torch ones have no simulator).
MANISKILL_TASKS = ["pick_place_train", "turn_faucet_train", "open_cabinet_door_train", "pick_cube"]

HORIZON = 10
#: Tolerance between two simulations of the same episode (the adapter's and the vector
#: env's scenes are separate PhysX scenes stepped with the same actions).
SIM_ATOL = 1e-4


# --------------------------------------------------------------------- terminal states
def _check_terminal_states(sim_backend: str, num_envs: int, episodes: int = 2) -> None:
    """The adapter and ``ManiSkillVectorEnv`` over one task, same seeds and actions.

    Both start from the seeds ``0 .. num_envs - 1`` (the adapter's first episodes
    after ``seed=0``) and take the same random actions. At every step their next
    observations agree; at the truncation step (``HORIZON``, every env at once: random
    joint-delta actions keep the Panda moving, so PickCube's success, placed and
    static, cannot end an episode earlier) the adapter's ``("next", "observation")``
    equals the vector env's ``info["final_observation"]``. Its next root observation is
    the reset one: it equals the vector env's reset observation for the adapter's
    episode seeds. (The vector env's own auto-reset draws unseeded initial states, from
    torch's global generator and its env's numpy episode generator, which no adapter
    seed reproduces, so the vector env is reset once more with the adapter's seeds, a
    full reset as the adapter's own is when every env is done.) The second episode is
    compared the same way.
    """
    import gymnasium as gym

    from torchrl_drs.envs import ManiSkillEnv

    env = ManiSkillEnv(
        "PickCube-v1", num_envs, sim_backend=sim_backend, max_episode_steps=HORIZON, seed=0
    )
    from mani_skill.vector.wrappers.gymnasium import ManiSkillVectorEnv

    vec = ManiSkillVectorEnv(
        gym.make(
            "PickCube-v1",
            num_envs=num_envs,
            sim_backend=sim_backend,
            max_episode_steps=HORIZON,
            obs_mode="state",
            reward_mode="sparse",
            render_backend="none",
        ),
        auto_reset=True,
        ignore_terminations=False,
    )
    try:
        td = env.reset()
        assert env.episode_seeds.tolist() == list(range(num_envs))
        obs_v, _ = vec.reset(seed=list(range(num_envs)))
        assert torch.allclose(td["observation"], obs_v.to(env.device)), "same seeds, same start"
        g = torch.Generator().manual_seed(0)
        dim = env.action_spec.shape[-1]
        for t in range(1, episodes * HORIZON + 1):
            action = torch.rand(num_envs, dim, generator=g) * 2 - 1
            td["action"] = action.to(env.device)
            out, td = env.step_and_maybe_reset(td)
            obs_v, _, term_v, trunc_v, info_v = vec.step(action.to(vec.device))
            done = out["next", "done"].reshape(-1).cpu()
            assert torch.equal(done, (term_v | trunc_v).reshape(-1).cpu())
            last = t % HORIZON == 0
            assert bool(done.all()) == last and bool(done.any()) == last, (
                f"step {t}: done envs {done.nonzero().reshape(-1).tolist()}; expected all at "
                f"the truncation step {HORIZON} and none before"
            )
            next_obs = out["next", "observation"]
            if not last:  # the same simulation on both sides
                torch.testing.assert_close(next_obs, obs_v.to(env.device), atol=SIM_ATOL, rtol=0)
                continue
            # the truncation step: the adapter's next observation is the true final one
            final = info_v["final_observation"].to(env.device)
            torch.testing.assert_close(next_obs, final, atol=SIM_ATOL, rtol=0)
            assert bool(out["next", "truncated"].all())
            assert (out["next", "elapsed_steps"] == HORIZON).all()
            # ... and the next root is the reset one (not the final one), elapsed steps 0
            assert not torch.allclose(td["observation"], next_obs)
            assert (td["elapsed_steps"] == 0).all()
            seeds = env.episode_seeds.tolist()
            assert -1 not in seeds, "a full reset: every env has its own seed"
            obs_v, _ = vec.reset(seed=seeds)
            torch.testing.assert_close(td["observation"], obs_v.to(env.device), atol=1e-6, rtol=0)
    finally:
        env.close()
        vec.close()


@pytest.mark.parametrize("num_envs", [64])
@pytest.mark.gpu
@needs_cuda
def test_terminal_states_match_maniskills_vector_env_on_the_gpu(num_envs: int) -> None:
    _check_terminal_states("physx_cuda", num_envs)


# ---------------------------------------------------------------------- partial resets
def _task_cfg(task: str, *overrides: str):
    from hydra import compose, initialize_config_module

    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return compose("learn", overrides=[f"task={task}", *overrides])


def _check_partial_reset(task: str, device: str, num_envs: int = 8, steps: int = 3) -> None:
    """A few random steps, a ``"_reset"`` mask over some envs, one more step."""
    from torchrl.envs.utils import step_mdp

    from torchrl_drs.trainer import make_env

    # ++: pick_cube's config has no reconfiguration_freq key (PickCube never reconfigures)
    cfg = _task_cfg(task, f"device={device}", "++task.env.reconfiguration_freq=0")
    env = make_env(cfg, num_envs=num_envs, seed=0)
    try:
        base = env.base_env
        assert base.sim_backend.startswith("physx_cuda" if device == "cuda" else "physx_cpu")
        td = env.reset()
        for _ in range(steps):
            td = step_mdp(env.rand_step(td))
        assert (td["elapsed_steps"] == steps).all()
        before = td["observation"].clone()
        mask = torch.zeros(num_envs, dtype=torch.bool)
        mask[[1, num_envs // 2, num_envs - 1]] = True
        on_env = mask.to(env.device)
        td.set("_reset", on_env.unsqueeze(-1))
        td = env.reset(td)
        elapsed = td["elapsed_steps"].reshape(-1).cpu()
        assert (elapsed[mask] == 0).all() and (elapsed[~mask] == steps).all(), elapsed.tolist()
        assert not torch.allclose(td["observation"][on_env], before[on_env]), (
            "the reset envs got a new initial state"
        )
        seeds = base.episode_seeds
        assert (seeds[mask] >= 0).any()
        if device == "cuda":  # one seed drives a GPU partial reset: the others say -1
            assert seeds[1] >= 0 and (seeds[mask][1:] == -1).all(), seeds.tolist()
        out = env.rand_step(td)  # the others continue where they were
        nxt = out["next", "elapsed_steps"].reshape(-1).cpu()
        assert (nxt[mask] == 1).all() and (nxt[~mask] == steps + 1).all(), nxt.tolist()
        assert bool(torch.isfinite(out["next", "observation"]).all())
        assert out["next", "stage"].shape == (num_envs, 1)
    finally:
        env.close()


@pytest.mark.parametrize("task", MANISKILL_TASKS)
@pytest.mark.gpu
@needs_cuda
def test_partial_resets_of_every_maniskill_family_on_the_gpu(task: str) -> None:
    _check_partial_reset(task, "cuda")


# ----------------------------------------------------------------------------- resume
def _drs_learn(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    # the drs-learn console script's function, run by this interpreter (no venv path needed)
    cmd = [sys.executable, "-c", "from torchrl_drs.cli import learn; learn()", *args]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HYDRA_FULL_ERROR": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    if proc.returncode != 0:
        raise AssertionError(
            f"drs-learn {' '.join(args)} failed ({proc.returncode}):\n"
            f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        )
    return proc


def _check_resume(run_dir: Path, device: str) -> None:
    common = [
        *ALGO_OVERRIDES,
        "task=pick_cube",
        f"device={device}",
        "log_every=256",
        "eval.every=512",
        "eval.episodes=2",
        "eval.num_envs=2",
        "checkpoint.every=512",
        f"hydra.run.dir={run_dir}",
    ]
    _drs_learn(*common, "total_steps=1024")
    ckpts = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    assert ckpts and ckpts[-1] == "checkpoint-000000001024", ckpts
    proc = _drs_learn(*common, "total_steps=2048", "resume=true")
    assert "resumed from" in proc.stdout and "at env step 1024" in proc.stdout, proc.stdout[-2000:]
    with (run_dir / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    steps = [int(float(r["step"])) for r in rows]
    assert steps == sorted(steps) and steps[-1] == 2048, steps
    assert any(s > 1024 for s in steps) and any(s <= 1024 for s in steps), steps
    assert any(
        r.get("eval/success_rate") not in (None, "") for r in rows if int(float(r["step"])) > 1024
    )
    assert (run_dir / "reward.pt").is_file()


@pytest.mark.gpu
@needs_cuda
def test_learn_then_resume_on_cuda(tmp_path: Path) -> None:
    _check_resume(tmp_path, "cuda")


# ----------------------------------------------------------------------- CPU twin
@pytest.mark.slow
def test_terminal_state_check_holds_on_the_cpu_simulator() -> None:
    """The GPU terminal-state check's own logic, on one CPU scene (``-m slow``)."""
    _check_terminal_states("physx_cpu", 1)
