"""Env-steps/s of raw ManiSkill3 vs :class:`torchrl_drs.envs.ManiSkillEnv`, side by side.

Both run the same task with the same number of envs and the same pre-drawn random
actions, in alternating blocks (raw, adapter, raw, adapter, ...) so that the
machine's drift hits both alike. Two ratios are printed: the median of the
per-round ratios, and best block vs best block (the least disturbed run of each,
the robust figure on a shared, noisy machine). Wall time and this process's CPU
time are both reported.

- raw, CPU simulation: ``num_envs`` ``gym.make(...)`` envs stepped in turn, each
  reset when done with the seeds the adapter uses, so that both loops simulate the
  very same episodes (checked: their final observations are equal);
  ``--raw-unseeded`` resets without a seed instead (ManiSkill's seeded reset costs
  about 1 ms more, but the loops then simulate different episodes).
- raw, GPU simulation: one ``gym.make(..., num_envs=N)`` env in ManiSkill's own
  ``ManiSkillVectorEnv`` (auto-reset: done scenes reset inside its ``step``), stepped
  with the same pre-drawn actions, which are put on the GPU once, before any timing.
  Both loops then run asynchronous GPU work: every timed block starts and ends with
  ``torch.cuda.synchronize()``, and the verdict uses wall time (this process's CPU
  time says little about GPU work). One full reset of each is also timed: the
  adapter's are seeded (a ManiSkill seed per scene, for which ManiSkill builds numpy
  generators of every scene), the vector env's are not.
- adapter: ``ManiSkillEnv`` driven by ``step_and_maybe_reset`` (what torchrl's
  collectors and ``rollout`` do), seeded resets included.
- ``--workers``: also ``torchrl.envs.ParallelEnv`` of ``num_envs`` worker processes,
  each a ``ManiSkillEnv(num_envs=1)``, against the in-process serial adapter.

Usage (about 1.5 minutes on 2 cores with ``--workers``)::

    OMP_NUM_THREADS=1 python benchmarks/bench_maniskill_env.py --workers
    # GPU simulation (scripts/gpu_check.sh runs these); not yet run on a GPU by this project
    python benchmarks/bench_maniskill_env.py --sim-backend physx_cuda --num-envs 4096 --rounds 10
"""

from __future__ import annotations

import argparse
import functools
import gc
import os
import platform
import statistics
import time

import torch

from torchrl_drs.envs.maniskill.vulkan import ensure_vulkan_icd

ensure_vulkan_icd()  # before gymnasium.make imports sapien


def _raw_runner(env_id: str, num_envs: int, gpu: bool, obs_mode: str, seed: int, same: bool):
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401
    import numpy as np

    kw = dict(obs_mode=obs_mode, reward_mode="sparse", render_backend="none")
    if gpu:
        from mani_skill.vector.wrappers.gymnasium import ManiSkillVectorEnv

        env = ManiSkillVectorEnv(
            gym.make(env_id, num_envs=num_envs, sim_backend="physx_cuda", **kw)
        )
        env.reset(seed=seed)

        def run(actions: torch.Tensor) -> None:
            actions = actions.to(env.device)
            for a in actions:
                env.step(a)

        run.env = env
        return run, env.close

    envs = [gym.make(env_id, sim_backend="physx_cpu", **kw) for _ in range(num_envs)]
    # ManiSkillEnv's documented seed streams: env i starts with seed + i, then draws
    # from default_rng([seed, i]); so both loops simulate the very same episodes.
    rngs = [np.random.default_rng([seed, i]) for i in range(num_envs)]
    for i, e in enumerate(envs):
        e.reset(seed=seed + i)

    def run(actions: torch.Tensor) -> None:
        for a in actions:
            for i, e in enumerate(envs):
                _, _, terminated, truncated, _ = e.step(a[i : i + 1])
                if bool(terminated | truncated):
                    if same:
                        e.reset(seed=int(rngs[i].integers(0, 2**31 - 1)))
                    else:
                        e.reset()

    def close() -> None:
        for e in envs:
            e.close()

    run.observation = lambda: torch.cat([e.unwrapped.get_obs() for e in envs])
    return run, close


def _torchrl_runner(env):
    state = {"td": env.reset()}
    shape = env.action_spec.shape

    def run(actions: torch.Tensor) -> None:
        td = state["td"]
        for a in actions:
            td.set("action", a.reshape(shape).to(env.device))
            _, td = env.step_and_maybe_reset(td)
        state["td"] = td

    run.observation = lambda: state["td"]["observation"]
    return run, env.close


def _sync() -> None:
    """Waits for the queued GPU work (a no-op without CUDA), so timers read finished work."""
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        torch.cuda.synchronize()


def _time(run, actions: torch.Tensor) -> tuple[float, float]:
    """(wall seconds, this process's CPU seconds) of one block, GPU work included."""
    gc.collect()
    _sync()
    t0, c0 = time.perf_counter(), time.process_time()
    run(actions)
    _sync()
    return time.perf_counter() - t0, time.process_time() - c0


def _reset_ms(reset, repeats: int = 3) -> float:
    """Best wall milliseconds of ``repeats`` calls of ``reset()`` (GPU work included)."""
    times = []
    for _ in range(repeats):
        _sync()
        t0 = time.perf_counter()
        reset()
        _sync()
        times.append(time.perf_counter() - t0)
    return 1e3 * min(times)


def _quartiles(values: list[float]) -> str:
    q = statistics.quantiles(values, n=4)
    return f"{q[0]:.3f}-{q[2]:.3f}"


def _compare(name_a, run_a, name_b, run_b, actions, rounds, num_envs, cpu_time=True):
    """Alternates blocks of ``run_a`` and ``run_b``; prints env-steps/s and b/a ratios."""
    run_a(actions[:20])  # warm up
    run_b(actions[:20])
    _sync()
    wall = {name_a: [], name_b: []}
    cpu = {name_a: [], name_b: []}
    for _ in range(rounds):
        for name, run in ((name_a, run_a), (name_b, run_b)):
            w, c = _time(run, actions)
            wall[name].append(w)
            cpu[name].append(c)
    frames = rounds * actions.shape[0] * num_envs
    res = {}
    clocks = (("wall", wall), ("cpu", cpu)) if cpu_time else (("wall", wall),)
    for clock, t in clocks:
        ratios = [a / b for a, b in zip(t[name_a], t[name_b], strict=True)]
        res[clock] = statistics.median(ratios)
        res[f"{clock}, best blocks"] = min(t[name_a]) / min(t[name_b])
        print(
            f"  [{clock} time] {name_a}: {frames / sum(t[name_a]):7.1f} env-steps/s, "
            f"{name_b}: {frames / sum(t[name_b]):7.1f} env-steps/s; ratio {name_b}/{name_a}: "
            f"median of {rounds} paired rounds {res[clock]:.3f} (quartiles "
            f"{_quartiles(ratios)}), best block vs best block "
            f"{res[f'{clock}, best blocks']:.3f}"
        )
    return res


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-id", default="PickCube-v1")
    parser.add_argument("--num-envs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=50, help="batched steps per block")
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument(
        "--sim-backend", default="auto", choices=["auto", "physx_cpu", "physx_cuda"]
    )
    parser.add_argument("--obs-mode", default="state")
    parser.add_argument("--workers", action="store_true", help="also time ParallelEnv workers")
    parser.add_argument(
        "--raw-unseeded",
        action="store_true",
        help="raw CPU loop resets without seeds (cheaper, but then it simulates other episodes)",
    )
    args = parser.parse_args()

    from torchrl_drs.envs import ManiSkillEnv

    adapter = ManiSkillEnv(
        args.env_id, args.num_envs, sim_backend=args.sim_backend, obs_mode=args.obs_mode, seed=0
    )
    gpu = adapter.sim_backend.startswith("physx_cuda")
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count()
    cuda = torch.cuda.get_device_name() if torch.cuda.is_available() else "none"
    print(
        f"machine: {platform.machine()}, os.cpu_count()={os.cpu_count()}, usable cores={cores}, "
        f"torch threads={torch.get_num_threads()}, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, cuda={cuda}"
    )
    print(
        f"task: {args.env_id}, num_envs={args.num_envs}, sim_backend={adapter.sim_backend}, "
        f"obs_mode={args.obs_mode}, {args.rounds} rounds x {args.steps} batched steps "
        f"(episodes of {adapter.max_episode_steps} steps, so resets are included)"
    )
    g = torch.Generator().manual_seed(0)
    dim = adapter.action_spec.shape[-1]
    actions = torch.rand(args.steps, args.num_envs, dim, generator=g) * 2 - 1
    if gpu:  # once, before timing: neither loop pays a host-to-device copy of its actions
        actions = actions.to(adapter.device)

    same = not (gpu or args.raw_unseeded)
    raw_run, raw_close = _raw_runner(args.env_id, args.num_envs, gpu, args.obs_mode, 0, same)
    ad_run, ad_close = _torchrl_runner(adapter)
    print(f"raw ManiSkill3 ({'same seeded episodes' if same else 'unseeded resets'}) vs adapter:")
    res = _compare("raw", raw_run, "adapter", ad_run, actions, args.rounds, args.num_envs)
    if same:  # the two loops did the same simulation work
        identical = torch.equal(raw_run.observation(), ad_run.observation())
        print(f"  same final observations in both loops: {identical}")
    clock = "wall" if gpu else "cpu"  # GPU work is not this process's CPU time
    best = res[f"{clock}, best blocks"]
    verdict = "meets" if best >= 0.95 else "MISSES"
    print(
        f"  -> adapter/raw = {best:.3f} ({clock} time, best blocks; median of paired rounds "
        f"{res[clock]:.3f}; {args.num_envs} envs, {adapter.sim_backend}): {verdict} the "
        ">= 0.95 goal"
    )
    if gpu:  # where the two loops differ: a full reset, every scene done (each episode here)
        ad_ms = _reset_ms(adapter.reset)  # seeded: a ManiSkill seed per scene
        raw_ms = _reset_ms(raw_run.env.reset)  # unseeded, as its auto-reset
        print(
            f"  a full reset of all {args.num_envs} scenes (once per {adapter.max_episode_steps}-step "
            f"episode): adapter {ad_ms:.1f} ms (seeded: ManiSkill seeds numpy generators for "
            f"every scene), raw {raw_ms:.1f} ms (unseeded)"
        )
    raw_close()

    if args.workers and not gpu:
        from torchrl.envs import ParallelEnv

        t0 = time.perf_counter()
        factory = functools.partial(
            ManiSkillEnv, args.env_id, 1, sim_backend="physx_cpu", obs_mode=args.obs_mode
        )
        par = ParallelEnv(args.num_envs, factory)
        par.set_seed(0)
        par_run, par_close = _torchrl_runner(par)
        start = time.perf_counter() - t0
        print(f"in-process serial vs worker processes (ParallelEnv start: {start:.1f} s):")
        # This process's CPU time says nothing about the workers: wall time only.
        _compare("serial", ad_run, "workers", par_run, actions, args.rounds, args.num_envs, False)
        par_close()
    ad_close()


if __name__ == "__main__":
    main()
