"""Env-steps/s of ways to batch Gymnasium's HalfCheetah-v5, side by side, vs :class:`HalfCheetahEnv`.

Every variant steps ``--num-envs`` cheetahs with the same uniform random actions
for ``--steps`` batched steps per block; the variants run in alternating blocks
(``--repeats`` rounds), so drift on a shared machine hits them alike. Printed:
env steps/s per variant (median and quartiles over rounds) and the median of the
per-round ratio to ``ours``.

- ``ours``: :class:`~torchrl_drs.envs.locomotion.halfcheetah.HalfCheetahEnv`
  driven by torchrl's ``step_and_maybe_reset`` (``MjData`` stepped in turn in
  this process, time-limit resets through the ``"_reset"`` mask), stage
  indicators appended as in training;
- ``ours_raw_step``: the same env's ``_step`` alone (no torchrl step/reset
  bookkeeping);
- ``gym_sync`` / ``gym_async``: ``gymnasium.make_vec("HalfCheetah-v5",
  vectorization_mode="sync"|"async")`` (numpy in, numpy out, Gymnasium's own
  auto-reset; async runs one worker process per env);
- ``torchrl_gymenv``: ``torchrl.envs.GymEnv("HalfCheetah-v5", num_envs=N)``
  (torchrl's wrapper around Gymnasium's vector env: an ``AsyncVectorEnv``, one
  worker process per env, so ``--skip gymenv`` at large ``--num-envs``) driven by
  ``step_and_maybe_reset``;
- ``mj_rollout``: ``mujoco.rollout`` of the batch, one env step (5 physics
  steps) per call, states in and out (physics only: no observation or reward;
  it does not carry the solver warm start, so it is not Gymnasium's trajectory).

    OMP_NUM_THREADS=1 python benchmarks/bench_halfcheetah_env.py              # 1-3 min
    OMP_NUM_THREADS=1 python benchmarks/bench_halfcheetah_env.py --num-envs 128 --steps 20 --skip async gymenv
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from _timing import OtherLoad, quartiles


def _ours(n: int, steps: int) -> Callable[[], float]:
    from torchrl.envs import TransformedEnv

    from torchrl_drs import StageIndicatorTransform
    from torchrl_drs.envs.locomotion.halfcheetah import HalfCheetahEnv

    env = TransformedEnv(HalfCheetahEnv(n, max_steps=1000, seed=0), StageIndicatorTransform({}))
    return _torchrl_steps(env, n, steps)


def _torchrl_steps(env: Any, n: int, steps: int) -> Callable[[], float]:
    """A timed loop of ``steps`` torchrl ``step_and_maybe_reset`` calls with seeded random actions."""
    gen = torch.Generator().manual_seed(0)
    td = env.reset()

    def run() -> float:
        nonlocal td
        t = time.perf_counter()
        for _ in range(steps):
            td["action"] = torch.rand(n, 6, generator=gen) * 2 - 1
            _, td = env.step_and_maybe_reset(td)
        return time.perf_counter() - t

    return run


def _ours_raw(n: int, steps: int) -> Callable[[], float]:
    from torchrl_drs.envs.locomotion.halfcheetah import HalfCheetahEnv

    env = HalfCheetahEnv(n, max_steps=10**9, seed=0)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)

    def run() -> float:
        t = time.perf_counter()
        for _ in range(steps):
            td["action"] = torch.rand(n, 6, generator=gen) * 2 - 1
            env._step(td)
        return time.perf_counter() - t

    return run


def _gym(mode: str) -> Callable[[int, int], Callable[[], float]]:
    def make(n: int, steps: int) -> Callable[[], float]:
        import gymnasium as gym

        env = gym.make_vec("HalfCheetah-v5", num_envs=n, vectorization_mode=mode)
        env.reset(seed=0)
        rng = np.random.default_rng(0)

        def run() -> float:
            t = time.perf_counter()
            for _ in range(steps):
                env.step(rng.uniform(-1, 1, (n, 6)).astype(np.float32))
            return time.perf_counter() - t

        return run

    return make


def _torchrl_gymenv(n: int, steps: int) -> Callable[[], float]:
    from torchrl.envs import GymEnv

    env = GymEnv("HalfCheetah-v5", num_envs=n)
    env.set_seed(0)
    return _torchrl_steps(env, n, steps)


def _mj_rollout(n: int, steps: int) -> Callable[[], float]:
    import mujoco
    from mujoco import rollout

    from torchrl_drs.envs.locomotion.halfcheetah import FRAME_SKIP, _base_model

    model = _base_model()
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros((n, mujoco.mj_stateSize(model, spec)))
    mujoco.mj_getState(model, data, state[0], spec)
    state[:] = state[0]
    rng = np.random.default_rng(0)

    def run() -> float:
        nonlocal state
        t = time.perf_counter()
        for _ in range(steps):
            ctrl = np.repeat(rng.uniform(-1, 1, (n, 1, 6)), FRAME_SKIP, axis=1)
            out, _ = rollout.rollout(model, data, state, ctrl)
            state = out[:, -1]
        return time.perf_counter() - t

    return run


VARIANTS: dict[str, Callable[[int, int], Callable[[], float]]] = {
    "ours": _ours,
    "ours_raw_step": _ours_raw,
    "gym_sync": _gym("sync"),
    "gym_async": _gym("async"),
    "torchrl_gymenv": _torchrl_gymenv,
    "mj_rollout": _mj_rollout,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=100, help="batched steps per block")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--skip", nargs="*", default=[], help="variants to leave out (substring match)"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    names = [v for v in VARIANTS if not any(s in v for s in args.skip)]
    n, steps = args.num_envs, args.steps
    print(
        f"HalfCheetah-v5, {n} envs, {steps} batched steps per block, {args.repeats} rounds; "
        f"os.cpu_count()={os.cpu_count()}, torch threads={torch.get_num_threads()}"
    )
    runs = {}
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp, open(os.devnull, "w") as sink:
        os.chdir(tmp)  # Gymnasium's model compile writes MUJOCO_LOG.TXT into the cwd
        try:
            with contextlib.redirect_stderr(sink):
                for name in names:
                    runs[name] = VARIANTS[name](n, steps)
        finally:
            os.chdir(cwd)
    for run in runs.values():  # warm-up
        run()
    rates: dict[str, list[float]] = {name: [] for name in names}
    load = OtherLoad()
    for _ in range(args.repeats):
        for name, run in runs.items():
            rates[name].append(n * steps / run())
    other = load.cores()
    ratio = {
        name: statistics.median(r / o for r, o in zip(rates[name], rates["ours"], strict=True))
        for name in names
        if "ours" in rates
    }
    print(f"{'variant':<16} {'env steps/s':>12} {'quartiles':>20} {'x ours':>8}")
    for name in names:
        q1, q3 = quartiles(rates[name])
        r = f"{ratio[name]:.2f}" if name in ratio else "-"
        print(
            f"{name:<16} {statistics.median(rates[name]):>12.0f} {f'{q1:.0f}-{q3:.0f}':>20} {r:>8}"
        )
    print(f"other jobs' load while timing: {other:.2f} cores")


if __name__ == "__main__":
    main()
