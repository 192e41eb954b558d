"""Env-steps/s of our ManiSkill families (pick-and-place, turn-faucet, cabinet door) vs ``PickCube-v1``.

All variants are :class:`torchrl_drs.envs.ManiSkillEnv` with ``--num-envs`` CPU envs,
stage indicators appended (as in training), driven by ``step_and_maybe_reset`` with
random actions, horizon 100; they run in alternating blocks of ``--steps`` batched
steps (each block long enough to include resets), so drift hits them alike. Printed:
steps/s per variant (best block and median) and the ratio to PickCube (best vs best).

- ``pick_cube``: ManiSkill's PickCube-v1 (one cube, never reconfigured);
- ``train-rf4`` / ``test-rf4``: the family on generated training / test objects, a
  new object every 4 episodes per env (the task configs' default);
- ``train-rf1``: a new object every episode (ManiSkill's default for one env);
- ``faucet-rf4``: ``TurnFaucetSet-v1`` on the generated training faucets
  (``pd_ee_delta_pose``), a new faucet every 4 episodes;
- ``door-rf4``: ``OpenCabinetDoorSet-v1`` (Fetch, ``pd_joint_vel``) on the generated
  training cabinets, a new cabinet and door every 4 episodes.

    OMP_NUM_THREADS=1 python benchmarks/bench_pick_place_env.py     # about 2 minutes
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from _timing import OtherLoad
from torchrl.envs import TransformedEnv

from torchrl_drs import StageIndicatorTransform
from torchrl_drs.envs import ManiSkillEnv, get_family

# name -> (task family, env kwargs); everything else (env id, control mode, horizon,
# stage indicators) comes from the family
VARIANTS = {
    "pick_cube": ("pick_cube", {}),
    "train-rf4": ("pick_place", {"split": "train", "reconfiguration_freq": 4}),
    "test-rf4": ("pick_place", {"split": "test", "reconfiguration_freq": 4}),
    "train-rf1": ("pick_place", {"split": "train", "reconfiguration_freq": 1}),
    "faucet-rf4": ("turn_faucet", {"split": "train", "reconfiguration_freq": 4}),
    "door-rf4": ("open_cabinet_door", {"split": "train", "reconfiguration_freq": 4}),
}


def make(family_name: str, kwargs: dict, num_envs: int) -> TransformedEnv:
    family = get_family(family_name)
    env = ManiSkillEnv(
        family.env_id,
        num_envs,
        control_mode=family.control_mode,
        max_episode_steps=family.horizon,
        seed=0,
        **kwargs,
    )
    return TransformedEnv(
        env, StageIndicatorTransform(dict(family.indicators), success_key=family.success_key)
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=4)
    parser.add_argument("--steps", type=int, default=150, help="batched steps per block")
    parser.add_argument("--rounds", type=int, default=4)
    args = parser.parse_args()
    torch.set_num_threads(1)
    envs = {name: make(fam, kw, args.num_envs) for name, (fam, kw) in VARIANTS.items()}
    tds = {name: env.reset() for name, env in envs.items()}
    rates: dict[str, list[float]] = {name: [] for name in envs}
    load = OtherLoad()
    for _ in range(args.rounds):
        for name, env in envs.items():
            td = tds[name]
            t0 = time.perf_counter()
            for _ in range(args.steps):
                td.set("action", env.action_spec.rand())
                _, td = env.step_and_maybe_reset(td)
            rates[name].append(args.steps * args.num_envs / (time.perf_counter() - t0))
            tds[name] = td
    print(
        f"{args.num_envs} CPU envs, {args.rounds} rounds x {args.steps} steps; other load {load.cores():.2f} cores"
    )
    base = max(rates["pick_cube"])
    for name, r in rates.items():
        print(
            f"  {name:10s} best {max(r):7.1f} env steps/s  median {statistics.median(r):7.1f}"
            f"  ratio to pick_cube (best/best) {max(r) / base:.2f}"
        )
    for env in envs.values():
        env.close()


if __name__ == "__main__":
    main()
