"""Cost of DrS reward learning: env-steps/s of the full DrS learning loop vs plain SAC, side by side.

Part 1 (the ratio). ``torchrl_drs.trainer.train`` runs twice per repeat on real
ManiSkill3 PickCube-v1 (CPU simulation), with the same env, budget, seed and SAC
settings, once with ``reward=sparse`` (plain SAC on the env's sparse reward) and
once with ``reward=drs`` in ``phase=learn`` (stage buffers filled every round, one
discriminator step per SAC update, or per ``--disc-every`` updates, the DrS reward
recomputed at sample time). The
order alternates per repeat (drs sparse, sparse drs, ...) so that drift of this
noisy machine hits both alike.

What is measured: ``log_every`` is set to ``algo.collector.train_every``, so the trainer logs
one metrics row per training round. The script wraps ``MetricsCSV.log`` (in this
process; the source is untouched) to stamp each row with ``time.perf_counter()``
and ``time.process_time()`` (a public method of the trainer's public class: the
script stops if it is gone). From the row of the first round with updates (step >=
``algo.collector.learning_starts``) to the last row it computes the steady rate
``(step_last - step_first) / (time_last - time_first)``: env steps/s of the rounds
that collect *and* update, with env creation, the random-action warm-up and the
final checkpoint / reward artifact all excluded (this equals what the csv's
``time/env_steps_per_s`` column gives between those rows). Nothing is subtracted. With the process CPU
clock the same steps give env steps per CPU-second: everything here runs in one
process (the CPU simulation included), so that rate does not count time the
process waited for a core; but the two vCPUs are hyperthreads of about one core,
so a busy sibling still slows it. ``wall`` (the whole ``train()`` call, env
creation included) is printed too, and so is the load other jobs put on the
machine during each run. The headline is the median over repeats of the
per-repeat ratio ``drs / sparse`` of the steady wall rates (goal >= 0.95).

Where the steady rounds' time goes: the trainer times its own phases with torchrl's
``timeit`` and logs the seconds each took per window as ``time/<phase>_s`` columns
of metrics.csv (one row per round here). The script sums them over the steady rows
(:data:`PHASES`; it stops with an error if one of those columns is missing, e.g.
after a phase was renamed in ``torchrl_drs.metrics.PHASES``) and prints ms per round
of each for both rewards; ``rest`` is the round's wall time minus those (the
non-finite check, the policy-weight sync, the checkpoint-interval check, the
progress bar).

The discriminator only trains once a head has both success and failure states.
A random policy on PickCube almost never grasps, so without demos no head gets
success data within a short budget and the "DrS" run would skip every
discriminator step. By default the script therefore writes ``--demo-states``
synthetic success states (random observations with the stage indicators set) as
a ``demos`` file, like a run with demos: every head then trains on every SAC
update once the first episodes end (``--learning-starts`` defaults to the step
where they end). ``--no-demos`` measures the loop without them. The table says in
how many update rounds the discriminator actually trained.

Part 2 (the explanation). Time per call of the pieces the DrS loop adds, at the
same sizes, on random data (no env): one SAC update (``rb.sample()`` +
``SACAgent.update``) with and without the sample-time reward transform, the
discriminator step exactly as the trainer runs it (``StageBuffers.sample`` + loss +
backward + Adam + the checks), and ``StageBuffers.extend`` of one round. From these
and part 1's sparse round time it prints the drs/sparse ratio they predict, and
the ratio with a direct-gather prototype of ``StageBuffers.sample`` (one
``randint`` + TensorDict gather per buffer, then split per head), written in this
file and not used by the trainer. (``StageBuffers.sample`` itself now draws one
``randint`` per head and pool, the draws of ``sample_success`` / ``sample_failure``,
gathered from the storages' observation column and joined in one concatenation;
it measured faster than the prototype.) ``--compile-disc`` adds the discriminator's
loss+backward+Adam with only the loss's own ops (no accuracies, no output TensorDict),
eagerly and under ``torch.compile`` (:func:`compiled_disc_step`), and the ratio the
compiled one would predict: the ceiling of that lever, which the trainer does not use
(it changes the last bits of the numerics).

``--preset sac_cpu`` runs part 1 on the point pick-and-place task with ``algo=sac_cpu``
as configured (128 envs, UTD 1/16, 2x128, batch 256; discriminator batch 256, 100
scripted demos), 24,576 env steps measured from step 14,336 (the discriminator has
failure data from step 12,800), one metrics row per 2,048 steps, and part 2 at those
sizes (obs 12). Besides the steady wall rate, every preset prints the ratio per
CPU-second and of the median per-window rate, which a burst of load moves less.

Usage (defaults: about 3-4 min on 2 cores, 6 train() runs)::

    OMP_NUM_THREADS=1 python benchmarks/bench_drs_overhead.py
    OMP_NUM_THREADS=1 python benchmarks/bench_drs_overhead.py --paper --repeats 2   # batch 1024, disc batch 1024, ~6 min
    OMP_NUM_THREADS=1 python benchmarks/bench_drs_overhead.py --skip-train   # micro only, ~30 s
    OMP_NUM_THREADS=1 python benchmarks/bench_drs_overhead.py --preset sac_cpu   # the CPU config, ~4 min
    OMP_NUM_THREADS=1 python benchmarks/bench_drs_overhead.py --preset sac_cpu --skip-train --compile-disc

This is a script, not a test: it asserts nothing about speed.
"""

from __future__ import annotations

import argparse
import csv
import gc
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import torch
from _timing import OtherLoad, machine_line, quartiles

if TYPE_CHECKING:
    from tensordict import TensorDictBase

    from torchrl_drs.modules import StageDiscriminator

#: part 2's rows of --compile-disc: the loss's own ops (no accuracies, no TensorDict), eager and compiled
BARE_DISC = "  disc: bare loss+backward+Adam, eager"
COMPILED_DISC = "  disc: bare loss+backward+Adam, compiled"

REWARDS = ("drs", "sparse")


# ------------------------------------------------------------------ helpers


def _fmt(values: list[float], digits: int = 1) -> str:
    q1, q3 = quartiles(values)
    return f"{statistics.median(values):.{digits}f} [{q1:.{digits}f}-{q3:.{digits}f}]"


def compose(reward: str, args: argparse.Namespace, demos: str | None):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module

    overrides = [
        f"reward={reward}",
        "phase=learn",
        "progress=false",
        "eval.episodes=0",
        f"seed={args.seed}",
        f"threads={args.threads}",
        f"total_steps={args.total_steps}",
        f"log_every={args.log_every or args.train_every}",
        "checkpoint.every=1000000000",
    ]
    if args.preset == "sac_cpu":  # the config's own sizes, on the point task
        overrides += ["task=point_pick_place_train", "algo=sac_cpu"]
    else:
        overrides += [
            f"algo.collector.num_envs={args.num_envs}",
            f"algo.collector.train_every={args.train_every}",
            f"algo.utd={args.utd}",
            f"algo.collector.learning_starts={args.learning_starts}",
            f"algo.replay.batch_size={args.batch_size}",
            f"algo.agent.hidden={args.hidden}",
            f"algo.agent.depth={args.depth}",
        ]
    if reward == "drs":
        overrides.append(f"reward.disc.batch_size={args.disc_batch_size}")
        overrides.append(f"reward.disc.every={args.disc_every}")
        if demos:
            overrides.append(f"demos={demos}")
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return hydra_compose("learn", overrides=overrides)


def read_rates(
    metrics: Path, learning_starts: int, stamps: list[tuple[int, float, float]]
) -> dict[str, float]:
    """Steady env-steps/s between the first round with updates and the last logged round.

    ``stamps`` are ``(step, perf_counter, process_time)`` taken as each metrics row
    was logged (the wall rate comes from the csv's ``time/env_steps_per_s`` alone and
    the CPU rate is NaN if they do not match the rows).
    """
    with metrics.open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("time/env_steps_per_s")]
    steps = [float(r["step"]) for r in rows]
    rates = [float(r["time/env_steps_per_s"]) for r in rows]
    elapsed = [s / v for s, v in zip(steps, rates, strict=True)]
    i0 = next(i for i, s in enumerate(steps) if s >= learning_starts)
    out = {
        "steady": (steps[-1] - steps[i0]) / (elapsed[-1] - elapsed[i0]),
        "since_start": rates[-1],
        "update_rounds": float(len(rows) - i0),
        "disc_rounds": float(sum(1 for r in rows[i0:] if r.get("disc/accuracy_head0"))),
        "round_s": (elapsed[-1] - elapsed[i0]) / max(1, len(rows) - 1 - i0),
        "steady_cpu": float("nan"),
        "round_cpu_s": float("nan"),
    }
    st = [x for x in stamps if x[0] in set(int(s) for s in steps)]
    out["window_median"] = float("nan")
    if len(st) == len(steps):
        (s0, w0, c0), (s1, w1, c1) = st[i0], st[-1]
        out["window_median"] = statistics.median(  # each steady window's own rate
            (b[0] - a[0]) / (b[1] - a[1]) for a, b in zip(st[i0:-1], st[i0 + 1 :], strict=True)
        )
        out["steady"] = (s1 - s0) / (w1 - w0)  # same as the csv's, from exact clocks
        out["steady_cpu"] = (s1 - s0) / (c1 - c0)
        out["round_s"] = (w1 - w0) / max(1, len(st) - 1 - i0)
        out["round_cpu_s"] = (c1 - c0) / max(1, len(st) - 1 - i0)
    return out


def write_demos(path: Path, obs_dim: int, n_indicators: int, n: int, seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, obs_dim, generator=g)
    if n_indicators:
        obs[:, -n_indicators:] = 1.0  # success states: every designed indicator holds
    torch.save({"next": {"observation": obs}}, path)


# ------------------------------------------------------------------ part 1
#: The trainer's timeit phases read from metrics.csv (``time/<phase>_s``) -> table label.
PHASES = {
    "collect": "collect (env + policy)",
    "replay_extend": "replay extend",
    "stage_routing": "stage routing",
    "replay_sample": "replay sample (+ reward)",
    "agent_update": "SAC update",
    "disc_step": "discriminator step",
    "logging": "logging",
}


def phase_ms_per_round(rows: list[dict[str, str]], i0: int) -> dict[str, float]:
    """ms per round in each of :data:`PHASES` over the rows after ``rows[i0]`` (a row holds its window's).

    Raises ``KeyError`` naming the missing ``time/<phase>_s`` columns: a phase the
    trainer no longer reports must not silently read 0.
    """
    missing = [p for p in PHASES if f"time/{p}_s" not in rows[0]]
    if missing:
        have = sorted(k for k in rows[0] if k.startswith("time/"))
        raise KeyError(
            f"metrics.csv has no column for the trainer phases {missing} (it has {have}); "
            "update PHASES here to torchrl_drs.metrics.PHASES"
        )
    steady = rows[i0 + 1 :]
    return {
        p: 1e3 * sum(float(r[f"time/{p}_s"]) for r in steady) / max(1, len(steady)) for p in PHASES
    }


def run_train(args: argparse.Namespace, tmp: Path) -> dict[str, list[dict[str, float]]]:
    import torchrl_drs.trainer as trainer
    from torchrl_drs.trainer import make_env, train

    # One env up front: the observation size for the demos file, and imports / Vulkan
    # shader caches warmed so that the first timed run is not penalised.
    probe_cfg = compose("sparse", args, None)
    t0 = time.perf_counter()
    env = make_env(probe_cfg, args.num_envs, seed=args.seed)
    obs_dim = int(env.observation_spec["observation"].shape[-1])
    env.close()
    n_ind = len(probe_cfg.task.get("indicators") or {})
    print(
        f"env probe: obs_dim={obs_dim}, {n_ind} designed indicators ({time.perf_counter() - t0:.1f} s)"
    )
    demos = None
    if not args.no_demos and args.preset == "sac_cpu":  # 100 scripted episodes, as the recipes use
        from torchrl_drs.envs.toy.point_pick_place import make_demos

        demos = str(tmp / "demos.pt")
        torch.save(make_demos(100, seed=args.seed).to_dict(), demos)
    elif not args.no_demos:
        demos = str(tmp / "demos.pt")
        write_demos(Path(demos), obs_dim, n_ind, args.demo_states, args.seed)

    results: dict[str, list[dict[str, float]]] = {r: [] for r in REWARDS}
    for rep in range(args.repeats):
        order = REWARDS if rep % 2 == 0 else REWARDS[::-1]
        for reward in order:
            cfg = compose(reward, args, demos)
            run_dir = tmp / f"rep{rep}-{reward}"
            stamps: list[tuple[int, float, float]] = []
            orig_log = trainer.MetricsCSV.log  # AttributeError if it is gone: no silent fallback

            def log(self, step, metrics, _orig=orig_log, _st=stamps):
                _st.append((int(step), time.perf_counter(), time.process_time()))
                return _orig(self, step, metrics)

            trainer.MetricsCSV.log = log  # time each logged round with both clocks
            gc.collect()
            load = OtherLoad()
            t0 = time.perf_counter()
            try:
                train(cfg, run_dir)
            finally:
                trainer.MetricsCSV.log = orig_log
            wall = time.perf_counter() - t0
            res = read_rates(run_dir / "metrics.csv", args.measure_from, stamps)
            with (run_dir / "metrics.csv").open() as f:
                rows = [r for r in csv.DictReader(f) if r.get("time/env_steps_per_s")]
            i0 = next((i for i, r in enumerate(rows) if float(r["step"]) >= args.measure_from))
            if len(rows) > i0 + 1:
                ms = phase_ms_per_round(rows, i0)
                res.update({f"ms/{p}": v for p, v in ms.items()})
                res["ms/rest"] = 1e3 * res["round_s"] - sum(ms.values())
            res["wall"] = wall
            res["other_load"] = load.cores()
            results[reward].append(res)
            print(
                f"  repeat {rep} {reward:<6}: steady {res['steady']:6.1f} env-steps/s "
                f"({res['steady_cpu']:6.1f} per CPU-s), since collector start "
                f"{res['since_start']:6.1f}, wall {wall:5.1f} s, "
                f"disc trained in {res['disc_rounds']:.0f}/{res['update_rounds']:.0f} update rounds, "
                f"other jobs' load {res['other_load']:.2f} cores",
                flush=True,
            )
    return results


def own_phases(
    pairs: list[tuple[dict[str, float], dict[str, float]]],
) -> tuple[list[float], list[float], list[float]]:
    """Per (drs, sparse) repeat: ms DrS's own phases add, the drs/sparse they alone give, logging's extra ms.

    The headline's spread is mostly the shared phases (the collector, the SAC update: the
    same code on both sides, yet +-10-20% between runs on these machines). What DrS's own
    code adds is read from its phases alone: the stage routing and the discriminator
    step, and what the sample-time reward and the stored stage entry add to sampling and
    extend; the ratio takes the shared phases as the sparse run's. The discriminator's
    window diagnostics (logging) are returned apart: this script logs every round (or
    every 2048 steps), a run every 10k steps or more.
    """
    own = [
        d["ms/stage_routing"]
        + d["ms/disc_step"]
        + sum(d[f"ms/{k}"] - sp[f"ms/{k}"] for k in ("replay_sample", "replay_extend"))
        for d, sp in pairs
    ]
    ratio = [
        sp["round_s"] * 1e3 / (sp["round_s"] * 1e3 + o)
        for (_, sp), o in zip(pairs, own, strict=True)
    ]
    log_ms = [d["ms/logging"] - sp["ms/logging"] for d, sp in pairs]
    return own, ratio, log_ms


def report_train(args: argparse.Namespace, results: dict[str, list[dict[str, float]]]) -> float:
    if args.preset == "sac_cpu":
        print(
            f"\nPart 1: train() on point_pick_place_train, algo=sac_cpu as configured (128 envs, "
            f"UTD 1/16, 2x128, batch 256), disc batch {args.disc_batch_size}, a disc step every "
            f"{args.disc_every} update(s), {args.total_steps} "
            f"env steps, measured from step {args.measure_from} (the discriminator trains from "
            f"the first episode ends, step 12800), {args.repeats} repeats per reward"
        )
    else:
        print(
            f"\nPart 1: train() on PickCube-v1, {args.total_steps} env steps, updates from step "
            f"{args.learning_starts} ({args.utd} per env step), {args.num_envs} envs, batch "
            f"{args.batch_size}, disc batch {args.disc_batch_size}, a disc step every "
            f"{args.disc_every} update(s), {args.repeats} repeats per reward"
        )
    cols = (
        ("steady", "steady env-steps/s"),
        ("steady_cpu", "per CPU-second"),
        ("since_start", "since start"),
        ("wall", "wall s"),
        ("other_load", "others' load, cores"),
    )
    print(f"  {'reward':<7}" + "".join(f" {title:>24}" for _, title in cols))
    for reward in REWARDS:
        rs = results[reward]
        print(f"  {reward:<7}" + "".join(f" {_fmt([r[k] for r in rs]):>24}" for k, _ in cols))
    pairs = list(zip(results["drs"], results["sparse"], strict=True))

    def ratios(key: str, inverse: bool = False) -> list[float]:
        return [s[key] / d[key] if inverse else d[key] / s[key] for d, s in pairs]

    steady = ratios("steady")
    print(f"  drs/sparse, steady env-steps/s (the headline): {_fmt(steady, 3)}")
    print(f"  drs/sparse, steady env-steps per CPU-second:   {_fmt(ratios('steady_cpu'), 3)}")
    print(f"  drs/sparse, median window rate:                {_fmt(ratios('window_median'), 3)}")
    print(f"  drs/sparse, since collector start:             {_fmt(ratios('since_start'), 3)}")
    print(f"  sparse/drs of whole train() wall time:         {_fmt(ratios('wall', True), 3)}")
    print(
        "  (median [quartiles] of the per-repeat ratios; wall time includes env creation and the final save)"
    )
    if all("ms/rest" in r for rs in results.values() for r in rs):
        per = f"{args.log_every}-step window" if args.log_every else "round"
        print(
            f"  where a steady {per}'s wall time goes (ms per {per}, median over repeats; timed "
            "inside train() with torchrl's timeit, the csv's time/<phase>_s columns):"
        )
        print(f"    {'part':<28} {'drs':>9} {'sparse':>9} {'drs - sparse':>13}")
        for part in (*PHASES, "rest", "round"):
            key = "round_s" if part == "round" else f"ms/{part}"
            scale = 1e3 if part == "round" else 1.0
            d = statistics.median(r[key] * scale for r in results["drs"])
            sp = statistics.median(r[key] * scale for r in results["sparse"])
            print(f"    {PHASES.get(part, part):<28} {d:9.1f} {sp:9.1f} {d - sp:13.1f}")
        print(
            "    (rest: the non-finite check, the policy-weight sync, the checkpoint-interval "
            "check, the progress bar)"
        )
        own, from_phases, log_ms = own_phases(pairs)
        print(
            f"  DrS's own phases add {_fmt(own, 1)} ms per {per} (and logging {_fmt(log_ms, 1)} "
            f"ms, once per window): drs/sparse from them alone, the shared phases taken as the "
            f"sparse run's = {_fmt(from_phases, 3)}"
        )
    med = statistics.median(steady)
    print(f"  -> drs/sparse = {med:.3f}: {'meets' if med >= 0.95 else 'MISSES'} the >= 0.95 goal")
    worst = max(r["other_load"] for rs in results.values() for r in rs)
    if worst > 0.25:
        print(
            f"  NOTE: other jobs kept up to {worst:.2f} cores busy during some runs: the repeats "
            "are disturbed; compare ratios within a repeat, or rerun with more --repeats"
        )
    # a metrics row is one round, or a --log-every window of several rounds (--preset sac_cpu:
    # 16): the per-call prediction of run_micro adds per round
    rounds_per_row = max(1, args.log_every // args.train_every) if args.log_every else 1
    return statistics.median(r["round_s"] for r in results["sparse"]) / rounds_per_row


# ------------------------------------------------------------------ part 2
def build_micro(args: argparse.Namespace, obs_dim: int, n_stages: int):
    """The pieces the DrS loop adds, on random data, wired like train() wires them."""
    from omegaconf import OmegaConf
    from tensordict import TensorDict
    from torchrl.data import Bounded, LazyTensorStorage, ReplayBuffer

    from torchrl_drs.agents import SACAgent
    from torchrl_drs.buffers import StageBuffers
    from torchrl_drs.builders import make_reward_learning
    from torchrl_drs.metrics import LoggingWindow
    from torchrl_drs.modules import StageDiscriminator
    from torchrl_drs.reward import StageRewardTransform
    from torchrl_drs.trainer import RunState, update_round

    torch.manual_seed(args.seed)
    g = torch.Generator().manual_seed(args.seed)
    n = args.micro_buffer

    def transitions(n: int) -> TensorDict:
        stage = torch.randint(0, n_stages + 1, (n, 1), generator=g)
        done = torch.rand(n, 1, generator=g) < 0.01
        return TensorDict(
            observation=torch.randn(n, obs_dim, generator=g),
            action=torch.rand(n, 4, generator=g) * 2 - 1,
            next=TensorDict(
                observation=torch.randn(n, obs_dim, generator=g),
                reward=torch.zeros(n, 1),
                stage=stage,
                done=done,
                terminated=done.clone(),
                truncated=torch.zeros_like(done),
                batch_size=[n],
            ),
            batch_size=[n],
        )

    data = transitions(n)
    disc = StageDiscriminator(obs_dim, n_stages, hidden=args.disc_hidden)
    rb_sparse = ReplayBuffer(storage=LazyTensorStorage(n), batch_size=args.batch_size)
    rb_sparse.extend(data)
    rb_drs = ReplayBuffer(storage=LazyTensorStorage(n), batch_size=args.batch_size)
    rb_drs.extend(data.clone())
    rb_drs.append_transform(StageRewardTransform(disc, formulation="drs"))

    def agent():
        torch.manual_seed(args.seed)
        return SACAgent(
            obs_dim,
            Bounded(-1.0, 1.0, shape=(4,)),
            hidden=args.hidden,
            depth=args.depth,
            gamma=0.8,
            tau=0.005,
            lr=3e-4,
        )

    agent_sparse, agent_drs = agent(), agent()

    # Stage buffers with rows in every B_j: one env per stage j, an episode of
    # constant stage j that ends at its last step, routed whole into B_j.
    per = max(args.disc_batch_size, n // (n_stages + 1))
    disc_cfg = {"lr": 3e-4, "batch_size": args.disc_batch_size, "threshold": 0.95}
    learning = make_reward_learning(  # the trainer's: fused Adam, the trainer's step
        OmegaConf.create(
            {
                "phase": "learn",
                "reward": {
                    "formulation": "drs",
                    "disc": {**disc_cfg, "min_episodes": 20, "capacity": 4 * per},
                },
            }
        ),
        disc,
        torch.device("cpu"),
    )
    stage_buffers = learning.buffers
    stage_buffers.extend(
        TensorDict(
            next=TensorDict(
                observation=torch.randn(n_stages + 1, per, obs_dim, generator=g),
                stage=torch.arange(n_stages + 1)[:, None, None].expand(n_stages + 1, per, 1),
                done=torch.zeros(n_stages + 1, per, 1, dtype=torch.bool).index_fill_(
                    1, torch.tensor([per - 1]), True
                ),
                batch_size=[n_stages + 1, per],
            ),
            batch_size=[n_stages + 1, per],
        )
    )
    window, state = LoggingWindow(args.num_envs, ["success"]), RunState()
    fixed_disc_batch = stage_buffers.sample(args.disc_batch_size)

    def sac_update(agent, rb):  # the trainer's round of one update: rb.sample + update + reads
        update_round(agent, rb, 1, state, window)
        window.values.clear()

    def disc_step():  # the trainer's step: StageBuffers.sample, loss, checks, Adam, accuracy reads
        learning.step(window.add)
        window.values.clear()

    def disc_fixed_batch():  # loss + backward + Adam only
        d = learning.loss(fixed_disc_batch)
        learning.optimizer.zero_grad(set_to_none=True)
        d["loss_discriminator"].backward()
        learning.optimizer.step()

    pieces = {}
    if args.compile_disc:
        disc_args = (learning.discriminator, learning.optimizer, fixed_disc_batch)
        compiled_step = compiled_disc_step(*disc_args)
        t0 = time.perf_counter()
        compiled_step()  # the first call compiles
        print(f"  (--compile-disc: torch.compile took {time.perf_counter() - t0:.1f} s)")
        pieces[BARE_DISC] = compiled_disc_step(*disc_args, compile=False)
        pieces[COMPILED_DISC] = compiled_step

    # one training round's collector batch [num_envs, train_every / num_envs]
    t_env = args.train_every // args.num_envs
    ext_sb = StageBuffers(n_stages, capacity=1_000_000)
    round_td = TensorDict(
        next=TensorDict(
            observation=torch.randn(args.num_envs, t_env, obs_dim, generator=g),
            stage=torch.randint(0, 2, (args.num_envs, t_env, 1), generator=g),
            done=torch.zeros(args.num_envs, t_env, 1, dtype=torch.bool).index_fill_(
                1, torch.tensor([t_env - 1]), True
            ),
            batch_size=[args.num_envs, t_env],
        ),
        batch_size=[args.num_envs, t_env],
    )

    return {
        "SAC update, sparse (rb.sample + update)": lambda: sac_update(agent_sparse, rb_sparse),
        "SAC update, drs (+ sample-time reward)": lambda: sac_update(agent_drs, rb_drs),
        "rb.sample, sparse": rb_sparse.sample,
        "rb.sample, drs (reward transform)": rb_drs.sample,
        "disc step (as in trainer)": disc_step,
        "  disc: StageBuffers.sample only": lambda: stage_buffers.sample(args.disc_batch_size),
        "  disc: loss+backward+Adam, fixed batch": disc_fixed_batch,
        "  disc: direct-gather sample (prototype)": lambda: direct_gather_sample(
            stage_buffers, args.disc_batch_size
        ),
        **pieces,
        "StageBuffers.extend (1 round)": lambda: ext_sb.extend(round_td),
    }


def compiled_disc_step(
    disc: StageDiscriminator,
    optimizer: torch.optim.Optimizer,
    batch: TensorDictBase,
    compile: bool = True,
) -> Callable[[], torch.Tensor]:
    """``--compile-disc``: the loss's arithmetic under ``torch.compile``, then its backward and Adam.

    What a compiled discriminator step could cost at best: the same ops as
    ``DiscriminatorLoss.forward`` (both sides' logits, the masked per-head BCE; the
    accuracies and the output TensorDict left out) in one compiled graph, forward and
    backward fused by inductor, on the same stacked per-head weights and the trainer's
    Adam. Float reassociation makes it differ from the eager step in the last bits, so
    this is a timing of a lever, not something the trainer runs. Its first call compiles;
    the step returns its loss (``tests/test_bench_drs_overhead.py`` compares it with
    ``DiscriminatorLoss``'s). ``compile=False``: the same ops eagerly, which separates
    what compiling gains from what leaving the accuracies and the TensorDict out does.

    Examples:
        >>> step = compiled_disc_step(disc, optimizer, stage_buffers.sample(256))  # doctest: +SKIP
        >>> loss = step()  # doctest: +SKIP
    """
    import torch.nn.functional as F

    success = batch["success", "observation"]
    failure = batch["failure", "observation"]
    active = batch["has_data"].any(-1) & ~disc.done_host()

    def core(success, failure, w1, b1, w2, b2, active):  # DiscriminatorLoss.forward's ops
        def logits(x):  # the library's own per-head pass, traced
            return disc.logits_per_head(x, weights=(w1, b1, w2, b2))

        per_head = 0.5 * (
            F.softplus(-logits(success)).mean(-1) + F.softplus(logits(failure)).mean(-1)
        )
        return (per_head * active).sum()

    compiled = torch.compile(core, dynamic=False) if compile else core

    def step():
        loss = compiled(success, failure, *disc.stacked(active), active)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return loss.detach()

    return step


def direct_gather_sample(stage_buffers, n: int):
    """What ``StageBuffers.sample(n)`` returns, drawn with one randint + gather per buffer.

    A prototype of a cheaper sampler (not used by the trainer): the heads' success and
    failure pools are unions of the same K + 1 buffers, so all the rows a step needs
    from buffer ``j`` are drawn at once from its storage, then split per head.
    ``StageBuffers.sample`` instead draws per head and pool (the same random numbers
    as ``sample_success`` / ``sample_failure``) and gathers from the storages'
    observation column, without a TensorDict per draw.
    """
    from tensordict import TensorDict

    from torchrl_drs.buffers import proportional_counts

    k_stages = stage_buffers.n_stages
    sizes = stage_buffers.sizes
    has = stage_buffers.has_data()
    need = [[0] * (k_stages + 1) for _ in range(k_stages)]  # need[k][j]: rows of B_j, both sides
    plan = []
    for k in range(k_stages):
        if not bool(has[k]):
            plan.append(None)
            continue
        succ = proportional_counts(sizes[k + 1 :], n)
        fail = proportional_counts(sizes[: k + 1], n)
        plan.append((succ, fail))
        for j, c in enumerate(fail):
            need[k][j] += c
        for j, c in enumerate(succ, start=k + 1):
            need[k][j] += c
    rows = []
    for j, buf in enumerate(stage_buffers._buffers):
        total = sum(need[k][j] for k in range(k_stages))
        idx = torch.randint(0, sizes[j], (total,)) if total else None
        rows.append(buf.storage[idx]["observation"] if total else None)
    offsets = [0] * (k_stages + 1)

    def take(j: int, c: int) -> torch.Tensor:
        out = rows[j][offsets[j] : offsets[j] + c]
        offsets[j] += c
        return out

    zeros = torch.zeros(n, stage_buffers._obs_dim)
    succ_rows, fail_rows = [], []
    for k in range(k_stages):
        if plan[k] is None:
            succ_rows.append(zeros)
            fail_rows.append(zeros)
            continue
        succ, fail = plan[k]
        fail_rows.append(torch.cat([take(j, c) for j, c in enumerate(fail) if c]))
        succ_rows.append(torch.cat([take(j, c) for j, c in enumerate(succ, start=k + 1) if c]))
    batch = [k_stages, n]
    return TensorDict(
        success=TensorDict(observation=torch.stack(succ_rows), batch_size=batch),
        failure=TensorDict(observation=torch.stack(fail_rows), batch_size=batch),
        has_data=has.unsqueeze(-1).expand(*batch),
        batch_size=batch,
    )


def run_micro(args: argparse.Namespace, sparse_round_s: float | None) -> None:
    # PickCube-v1 state + 2 indicators (or the point task's 10 + 2); grasped, placed, success
    obs_dim, n_stages = (12 if args.preset == "sac_cpu" else 44), 3
    fns = build_micro(args, obs_dim, n_stages)
    names = list(fns)
    for fn in fns.values():  # warm up
        for _ in range(3):
            fn()
    ms: dict[str, list[float]] = {k: [] for k in names}
    load = OtherLoad()
    for r in range(args.micro_rounds):
        rot = names[r % len(names) :] + names[: r % len(names)]
        for name in rot:
            calls = args.micro_calls if name.startswith("SAC") else 5 * args.micro_calls
            gc.collect()
            t0 = time.perf_counter()
            for _ in range(calls):
                fns[name]()
            ms[name].append((time.perf_counter() - t0) / calls * 1e3)
    print(
        f"\nPart 2: time per call, batch {args.batch_size}, disc batch {args.disc_batch_size} per head "
        f"(K={n_stages}), MLPs {args.depth}x{args.hidden}; median [quartiles] of {args.micro_rounds} rounds; "
        f"other jobs' load {load.cores():.2f} cores"
    )
    ref = ms["SAC update, sparse (rb.sample + update)"]
    for name in names:
        pct = [100 * a / b for a, b in zip(ms[name], ref, strict=True)]
        print(
            f"  {name:<42} {_fmt(ms[name], 3):>26} ms   {statistics.median(pct):6.1f}% of a SAC update"
        )
    n_updates = max(1, round(args.train_every * args.utd))
    med = {k: statistics.median(v) for k, v in ms.items()}
    transform_ms = med["rb.sample, drs (reward transform)"] - med["rb.sample, sparse"]
    disc_steps = n_updates / args.disc_every  # per round, on average
    extra_ms = (
        n_updates * transform_ms
        + disc_steps * med["disc step (as in trainer)"]
        + med["StageBuffers.extend (1 round)"]
    )
    print(
        f"  DrS adds per training round ({n_updates} updates, {disc_steps:g} disc steps): "
        f"{extra_ms:.1f} ms = {n_updates} x reward transform {transform_ms:.3f} + {disc_steps:g} x "
        f"disc step {med['disc step (as in trainer)']:.3f} + one extend"
    )
    fast_ms = (
        n_updates * transform_ms
        + disc_steps
        * (
            med["disc step (as in trainer)"]
            - med["  disc: StageBuffers.sample only"]
            + med["  disc: direct-gather sample (prototype)"]
        )
        + med["StageBuffers.extend (1 round)"]
    )
    print(
        f"  with the direct-gather stage sampling (prototype above) it would add {fast_ms:.1f} ms"
    )
    compiled = med.get(COMPILED_DISC)
    compiled_ms = None
    if compiled is not None:  # the step with its loss+backward+Adam compiled
        compiled_ms = extra_ms - disc_steps * (
            med["  disc: loss+backward+Adam, fixed batch"] - compiled
        )
        print(
            f"  with the compiled loss+backward+Adam (--compile-disc) it would add {compiled_ms:.1f} ms"
        )
    if sparse_round_s:
        pred = sparse_round_s / (sparse_round_s + extra_ms / 1e3)
        pred_fast = sparse_round_s / (sparse_round_s + fast_ms / 1e3)
        print(
            f"  with part 1's sparse round of {sparse_round_s * 1e3:.0f} ms (wall), that predicts "
            f"drs/sparse = {pred:.3f} now, {pred_fast:.3f} with direct-gather sampling"
        )
        if compiled_ms is not None:
            pred_c = sparse_round_s / (sparse_round_s + compiled_ms / 1e3)
            print(f"  and {pred_c:.3f} with the compiled loss+backward+Adam")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--total-steps", type=int, default=1536)
    parser.add_argument(
        "--learning-starts",
        type=int,
        default=448,
        help="first round with updates (a multiple of --train-every avoids a torchrl warning)",
    )
    parser.add_argument("--num-envs", type=int, default=4)
    parser.add_argument(
        "--train-every",
        type=int,
        default=64,
        help="env steps per round (algo.collector.train_every)",
    )
    parser.add_argument(
        "--utd", type=float, default=0.5, help="SAC updates per env step (algo.utd)"
    )
    parser.add_argument("--batch-size", type=int, default=128, help="SAC batch (paper: 1024)")
    parser.add_argument("--disc-batch-size", type=int, default=128, help="per head (paper: 1024)")
    parser.add_argument(
        "--disc-every",
        type=int,
        default=1,
        help="reward.disc.every: agent updates per discriminator step (1: the paper's)",
    )
    parser.add_argument("--hidden", type=int, default=256)
    parser.add_argument("--depth", type=int, default=3)
    parser.add_argument("--paper", action="store_true", help="batch 1024, disc batch 1024, 3x256")
    parser.add_argument(
        "--preset",
        choices=("pickcube", "sac_cpu"),
        default="pickcube",
        help="sac_cpu: task=point_pick_place_train algo=sac_cpu with the config's sizes, "
        "24576 steps measured from 14336, log every 2048, disc batch 256, scripted demos",
    )
    parser.add_argument("--log-every", type=int, default=None, help="default: --train-every")
    parser.add_argument("--measure-from", type=int, default=None, help="default: --learning-starts")
    parser.add_argument(
        "--repeats", type=int, default=3, help="train() runs per reward, interleaved"
    )
    parser.add_argument("--no-demos", action="store_true", help="no synthetic success demos")
    parser.add_argument("--demo-states", type=int, default=2000)
    parser.add_argument("--threads", type=int, default=1, help="cfg.threads (train sets torch's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-train", action="store_true", help="part 2 only")
    parser.add_argument("--skip-micro", action="store_true", help="part 1 only")
    parser.add_argument("--micro-rounds", type=int, default=6)
    parser.add_argument(
        "--micro-calls",
        type=int,
        default=10,
        help="SAC updates per block (x5 for the small pieces)",
    )
    parser.add_argument("--micro-buffer", type=int, default=20_000)
    parser.add_argument(
        "--compile-disc",
        action="store_true",
        help="part 2 also times the discriminator's loss+backward+Adam with the loss's "
        "arithmetic under torch.compile (a lever's ceiling; the trainer runs it eagerly)",
    )
    args = parser.parse_args()
    if args.paper:
        args.batch_size, args.disc_batch_size, args.hidden, args.depth = 1024, 1024, 256, 3
    if args.preset == "sac_cpu":  # what the part-2 sizes and the run read
        args.num_envs, args.train_every, args.utd, args.batch_size = 128, 128, 0.0625, 256
        args.hidden, args.depth, args.disc_batch_size = 128, 2, 256
        if args.total_steps == parser.get_default("total_steps"):
            args.total_steps = 24_576
        args.log_every = args.log_every or 2048
        args.measure_from = args.measure_from or 14_336
    args.measure_from = args.measure_from or args.learning_starts
    args.disc_hidden = 32  # conf/reward/drs.yaml
    torch.set_num_threads(args.threads)

    print(machine_line())
    sparse_round_s = None
    if not args.skip_train:
        with tempfile.TemporaryDirectory(prefix="bench_drs_") as tmp:
            results = run_train(args, Path(tmp))
        sparse_round_s = report_train(args, results)
    if not args.skip_micro:
        run_micro(args, sparse_round_s)


if __name__ == "__main__":
    main()
