"""The DrS learning loop at its compute limit: ``train()`` vs a minimal hand-written loop, side by side.

Both loops run the DrS learning phase (``reward=drs``, ``phase=learn``) on the point
pick-and-place task (``task=point_pick_place_train``, ``algo=sac_cpu``: 128 batched
envs, one training round per batched step, 8 SAC updates per round, 2x128 networks,
batch 256), with 100 scripted demos in the top stage buffer, one torch thread, in
this process:

- ``ours``: ``torchrl_drs.trainer.train(cfg)``: torchrl ``Collector`` -> torchrl
  ``ReplayBuffer`` with the sample-time ``StageRewardTransform`` -> ``SACAgent``
  (torchrl ``SACLoss``) -> ``StageBuffers`` routing and sampling ->
  ``DiscriminatorLoss`` step, episode tracking and per-window logging.
- ``hand``: the same work written flat in this file with plain tensors: the same env
  class as the trainer builds it (``make_env``: ``PointPickPlaceEnv`` with its
  ``StageIndicatorTransform``), stepped with ``env.step`` / a masked ``env.reset``
  (no collector); a preallocated ring buffer indexed with ``torch.randint``; the DrS
  reward computed from the sampled next states with the current discriminator; a
  CleanRL-style SAC (``bench_sac_update.PlainSAC``, same sizes, fused Adam, gamma,
  tau, lr, entropy tuning as ``algo=sac_cpu``); the StageBuffers semantics (an ended
  episode goes whole to ``B_K`` on success, else steps ``0..t*`` of its highest stage
  ``m`` to ``B_m``; head ``k`` draws success states from ``B_{k+1..K}`` and failure
  states from ``B_{0..k}`` in proportion to their sizes) with all ``K + 1`` buffers
  in one preallocated tensor, one gather per discriminator step; the same
  discriminator (``K`` heads of ``Linear(12, 32) -> Sigmoid -> Linear(32, 1)``, Adam
  3e-4, batch ``--disc-batch-size`` per head and side). Counters are read once per
  logging window.

Head early stop is off in both (``reward.disc.threshold=1.0``: a reach rate never
exceeds it), so both train every head on every update once it has data; the heads
get failure data when the first episodes end (step 12,800: 128 envs x the 100-step
time limit).

What is timed: both loops run ``--total-steps`` env steps from scratch; the rates
are over the steps from ``--measure-from`` on (the discriminator trains throughout
them), wall and process CPU time. By default the hand-written loop runs *inside*
``train()``'s process, window by window: each time ``train()`` ends a logging window
(``log_window``), the hand-written loop runs its own window of the same
``--log-every`` env steps, with its own torch random stream (swapped in and out, so
neither loop changes the other's draws). Each window is timed on its own clocks, so
every ours window has a hand window of the same steps right beside it in time, and
the drift of a shared machine (these vCPUs' speed moves by 20% between runs minutes
apart, with nothing else running) hits both alike. Rounds alternate which of the pair
runs first (even rounds: ours' window, then the hand one; odd rounds: the hand one
first). ``--sequential`` runs each loop as a whole run of its own instead (the rounds
alternate the order), as this script did before.

The per-piece table gives ms per 1000 env steps of the measured steps in each piece,
``ours`` from the trainer's own timeit phases (metrics.csv ``time/<phase>_s``,
:data:`torchrl_drs.metrics.PHASES`), ``hand`` from ``perf_counter`` around the same
pieces; ``rest`` is what the phases leave out. The headline is the median (and
quartiles) over rounds of the ratio ``ours / hand`` of the wall rates over the
round's measured windows together (goal >= 0.90); the spread of single window pairs
is printed too. The last line is exactly ``ours/hand-written = X.XX (quartiles A-B)``.

``--hand-sparse`` adds a third loop per round: the hand-written one without DrS (the
env's sparse reward stored and sampled, no stage buffers, no discriminator), and
prints the hand-written loop's own drs/sparse ratio.

``ours`` steps its optimisers with :class:`torchrl_drs.optim.DirectAdam` (torch's
fused Adam kernel called directly: the same update, less Python per step); the
hand-written loops use ``torch.optim.Adam(fused=True)``, what a hand-written loop
would. ``--hand-direct-adam`` gives them ``DirectAdam`` too, which shows the ratio
without the optimiser step's Python on either side.

Usage (default: 4 rounds, about 2 minutes on an idle core)::

    OMP_NUM_THREADS=1 python benchmarks/bench_loop_limit.py
    OMP_NUM_THREADS=1 python benchmarks/bench_loop_limit.py --hand-sparse
    OMP_NUM_THREADS=1 python benchmarks/bench_loop_limit.py --rounds 6 --total-steps 32768
    OMP_NUM_THREADS=1 python benchmarks/bench_loop_limit.py --sequential

This is a script, not a test: it asserts nothing about speed.
"""

from __future__ import annotations

import argparse
import csv
import gc
import math
import statistics
import tempfile
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from _timing import OtherLoad, machine_line, quartiles
from torch import nn

from torchrl_drs.metrics import PHASES

#: Pieces of a loop: the trainer's timed phases (torchrl_drs.metrics.PHASES) but eval.
PIECES = tuple(p for p in PHASES if p != "eval")
LABELS = {
    "collect": "collect (env + policy)",
    "replay_extend": "replay extend",
    "stage_routing": "stage routing",
    "replay_sample": "replay sample (+ reward)",
    "agent_update": "SAC update",
    "disc_step": "discriminator step",
    "logging": "episodes + logging",
    "rest": "rest",
}


def compose(args: argparse.Namespace, demos: Path, extra: list[str] | None = None):
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module

    overrides = [
        "task=point_pick_place_train",
        "algo=sac_cpu",
        "reward=drs",
        "phase=learn",
        f"reward.disc.batch_size={args.disc_batch_size}",
        "reward.disc.threshold=1.0",  # head early stop off (see the docstring)
        f"demos={demos}",
        f"total_steps={args.total_steps}",
        f"log_every={args.log_every}",
        "eval.every=0",
        "eval.episodes=0",
        "checkpoint.every=1000000000",
        "progress=false",
        f"seed={args.seed}",
        "threads=1",
        *(extra or []),
    ]
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return hydra_compose("learn", overrides=overrides)


# ------------------------------------------------------------------------ ours
def run_ours(args: argparse.Namespace, demos: Path, out: Path) -> dict[str, float]:
    import torchrl_drs.trainer as trainer

    cfg = compose(args, demos, args.ours_override)
    stamps: dict[int, tuple[float, float]] = {}
    orig_log = trainer.MetricsCSV.log  # AttributeError if it is gone: no silent fallback

    def log(self, step, metrics, _orig=orig_log):
        stamps[int(step)] = (time.perf_counter(), time.process_time())
        return _orig(self, step, metrics)

    trainer.MetricsCSV.log = log
    try:
        trainer.train(cfg, out)
    finally:
        trainer.MetricsCSV.log = orig_log
    with (out / "metrics.csv").open() as f:
        rows = [r for r in csv.DictReader(f) if r.get("time/window_env_steps_per_s")]
    measured = [r for r in rows if int(float(r["step"])) - args.log_every >= args.measure_from]
    missing = [p for p in PIECES if f"time/{p}_s" not in rows[0]]
    if missing or not measured:
        raise KeyError(f"metrics.csv lacks time/<phase>_s for {missing} or has no measured rows")
    s0, s1 = args.measure_from, int(float(measured[-1]["step"]))
    (w0, c0), (w1, c1) = stamps[s0], stamps[s1]
    res = {"steps": s1 - s0, "wall": w1 - w0, "cpu": c1 - c0}
    res.update({p: sum(float(r[f"time/{p}_s"]) for r in measured) for p in PIECES})
    res["disc_windows"] = sum(1 for r in measured if r.get("disc/accuracy_head0"))
    res["windows"] = len(measured)
    return res


# ------------------------------------------------------------------------ hand
class HandLoop:
    """The DrS learning phase written flat: ring buffer, flat stage buffers, plain SAC, plain discriminator."""

    def __init__(self, args: argparse.Namespace, demos: Path, drs: bool = True) -> None:
        from bench_sac_update import PlainSAC

        from torchrl_drs.builders import make_env, stage_buffer_capacity, updates_per_round

        cfg = compose(args, demos)
        torch.manual_seed(cfg.seed)
        a = cfg.algo
        self.n_envs, self.total = a.collector.num_envs, cfg.total_steps
        self.learning_starts, self.n_updates = a.collector.learning_starts, updates_per_round(cfg)
        self.batch, self.disc_batch, self.log_every = (
            a.replay.batch_size,
            args.disc_batch_size,
            args.log_every,
        )
        self.env = make_env(cfg, self.n_envs, seed=cfg.seed)
        obs_dim = int(self.env.observation_spec["observation"].shape[-1])
        act_dim = int(self.env.action_spec.shape[-1])
        self.K = len(cfg.task.indicators) + 1
        sac_args = argparse.Namespace(hidden=a.agent.hidden, depth=a.agent.depth, device="cpu")
        self.sac = PlainSAC(sac_args, fused=True, obs_dim=obs_dim, act_dim=act_dim)
        self.sac.gamma, self.sac.tau = float(a.agent.gamma), float(a.agent.tau)
        # replay ring buffer (capacity = total_steps, as algo.replay.buffer_size=null)
        cap = int(a.replay.get("buffer_size") or cfg.total_steps)
        self.cap, self.size, self.cursor = cap, 0, 0
        self.obs = torch.empty(cap, obs_dim)
        self.act = torch.empty(cap, act_dim)
        self.nobs = torch.empty(cap, obs_dim)
        self.nstage = torch.empty(cap, dtype=torch.long)
        self.term = torch.empty(cap, 1, dtype=torch.bool)
        # stage buffers B_0..B_K in one tensor; per-env episode rows until the episode ends
        scap = stage_buffer_capacity(cfg)
        self.scap = scap
        self.stage_rows = torch.empty(self.K + 1, scap, obs_dim)
        self.ssize = [0] * (self.K + 1)
        self.scursor = [0] * (self.K + 1)
        horizon = int(cfg.task.get("horizon") or 100) + 1
        self.ep_obs = torch.zeros(self.n_envs, horizon, obs_dim)
        self.ep_stage = torch.zeros(self.n_envs, horizon, dtype=torch.long)
        self.ep_len = torch.zeros(self.n_envs, dtype=torch.long)
        self.env_ids = torch.arange(self.n_envs)
        demo = torch.load(demos, weights_only=True)["next"]["observation"]
        self._put(self.K, demo.reshape(-1, obs_dim))
        # the discriminator: K heads, stacked
        hid = int(cfg.reward.disc.hidden)
        self.w1 = nn.Parameter(torch.empty(self.K, hid, obs_dim))
        self.b1 = nn.Parameter(torch.empty(self.K, hid))
        self.w2 = nn.Parameter(torch.empty(self.K, hid))
        self.b2 = nn.Parameter(torch.empty(self.K))
        for k in range(self.K):
            lin1, lin2 = nn.Linear(obs_dim, hid), nn.Linear(hid, 1)
            with torch.no_grad():
                self.w1[k], self.b1[k] = lin1.weight, lin1.bias
                self.w2[k], self.b2[k] = lin2.weight[0], lin2.bias[0]
        self.disc_params = [self.w1, self.b1, self.w2, self.b2]
        self.disc_opt = torch.optim.Adam(self.disc_params, lr=float(cfg.reward.disc.lr), fused=True)
        if args.hand_direct_adam:  # the same update, bitwise (torchrl_drs/optim.py)
            from torchrl_drs.optim import DirectAdam

            for name in ("q_opt", "actor_opt", "alpha_opt"):
                setattr(self.sac, name, DirectAdam(getattr(self.sac, name).param_groups))
            self.disc_opt = DirectAdam(self.disc_opt.param_groups)
        self.trained = torch.zeros(self.K, dtype=torch.bool)
        self.drs = drs  # False: the env's sparse reward, no stage buffers, no discriminator
        self.env_rew = torch.empty(cap, 1)
        self.t = dict.fromkeys(PIECES, 0.0)
        self.disc_steps = 0

    def _put(self, j: int, rows: torch.Tensor) -> None:
        n = rows.shape[0]
        if n == 0:
            return
        idx = (self.scursor[j] + torch.arange(n)) % self.scap
        self.stage_rows[j, idx] = rows
        self.scursor[j] = (self.scursor[j] + n) % self.scap
        self.ssize[j] = min(self.scap, self.ssize[j] + n)

    def _disc_logits(self, obs: torch.Tensor) -> torch.Tensor:  # [..., D] -> [..., K]
        h = torch.sigmoid(torch.einsum("...d,khd->...kh", obs, self.w1) + self.b1)
        return (h * self.w2).sum(-1) + self.b2

    def _reward(self, nobs: torch.Tensor, stage: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            h = torch.tanh(self._disc_logits(nobs)) * self.trained
        h = torch.cat([h, h.new_zeros(h.shape[0], 1)], -1).gather(-1, stage[:, None])
        return (3.0 * stage[:, None] + h) / (3.0 * self.K) - 2.0

    def _route(self, nobs: torch.Tensor, stage: torch.Tensor, done: torch.Tensor) -> None:
        self.ep_obs[self.env_ids, self.ep_len] = nobs
        self.ep_stage[self.env_ids, self.ep_len] = stage
        self.ep_len += 1
        if not bool(done.any()):
            return
        ended = done.nonzero().squeeze(-1)
        obs, stg, length = self.ep_obs[ended], self.ep_stage[ended], self.ep_len[ended]
        t = torch.arange(obs.shape[1])
        valid = t < length[:, None]
        m = torch.where(valid, stg, -1).amax(1)
        t_star = torch.where(valid & (stg == m[:, None]), t, -1).amax(1)
        keep = valid & ((m[:, None] == self.K) | (t <= t_star[:, None]))
        rows, dest = obs[keep], m[:, None].expand_as(keep)[keep]
        for j in range(self.K + 1):
            self._put(j, rows[dest == j])
        self.ep_len[ended] = 0
        self.episodes += ended.numel()
        self.successes += (m == self.K).sum()

    def _disc_step(self) -> None:
        sizes = self.ssize
        from torchrl_drs.buffers import proportional_counts

        has = [sum(sizes[k + 1 :]) > 0 and sum(sizes[: k + 1]) > 0 for k in range(self.K)]
        if not any(has):
            return
        n = self.disc_batch
        buf, counts = [], []  # per (head, side) row: which buffer
        for k in range(self.K):
            for pools in (range(k + 1, self.K + 1), range(0, k + 1)):  # success, failure
                c = (
                    proportional_counts([sizes[j] for j in pools], n)
                    if has[k]
                    else [n] + [0] * (len(pools) - 1)
                )
                buf += list(pools)
                counts += c
        j = torch.repeat_interleave(torch.tensor(buf), torch.tensor(counts))
        i = (torch.rand(j.shape[0]) * torch.tensor(sizes, dtype=torch.float32)[j]).long()
        x = self.stage_rows[j, i].view(self.K, 2, n, -1)  # one gather for every head and side
        h = torch.sigmoid(torch.einsum("ksnd,khd->ksnh", x, self.w1) + self.b1[:, None, None])
        logits = (h * self.w2[:, None, None]).sum(-1) + self.b2[:, None, None]
        active = torch.tensor(has)
        per_head = 0.5 * (F.softplus(-logits[:, 0]).mean(-1) + F.softplus(logits[:, 1]).mean(-1))
        loss = (per_head * active).sum()
        self.disc_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.disc_opt.step()
        self.trained |= active
        with torch.no_grad():
            acc = 0.5 * ((logits[:, 0] > 0).float().mean(-1) + (logits[:, 1] < 0).float().mean(-1))
        self.acc_sum += acc
        self.disc_steps += 1

    def start(self, measure_from: int) -> None:
        """Resets the env and the window counters; :meth:`advance` then runs the loop."""
        self.td = self.env.reset()
        self.cur_obs = self.td["observation"]
        self.step, self.stamps, self.next_log = 0, {}, self.log_every
        self.measure_from = measure_from
        self.episodes, self.successes = 0, torch.zeros((), dtype=torch.long)
        self.acc_sum, self.rew_sum, self.loss_sum = (
            torch.zeros(self.K),
            torch.zeros(()),
            torch.zeros(()),
        )

    def advance(self, until: int) -> None:
        """Runs the loop until ``until`` env steps (or ``total_steps``) are done."""
        from tensordict import TensorDict

        env, n, obs, measure_from = self.env, self.n_envs, self.cur_obs, self.measure_from
        stamps, step, next_log = self.stamps, self.step, self.next_log
        clock = time.perf_counter
        t = self.t
        while step < min(until, self.total):
            timing = step >= measure_from
            if timing and measure_from not in stamps:
                stamps[measure_from] = (time.perf_counter(), time.process_time())
            t0 = clock()
            if step < self.learning_starts:
                action = torch.rand(n, self.act.shape[1]) * 2 - 1
            else:
                with torch.no_grad():
                    action, _ = self.sac.actor.sample(obs)
            td = env.step(TensorDict(observation=obs, action=action, batch_size=[n]))
            nxt = td["next"]
            nobs, stage = nxt["observation"], nxt["stage"].squeeze(-1)
            done, term = nxt["done"].squeeze(-1), nxt["terminated"]
            next_obs = nobs
            if bool(done.any()):
                reset = env.reset(TensorDict(_reset=done.unsqueeze(-1), batch_size=[n]))
                next_obs = torch.where(done[:, None], reset["observation"], nobs)
            t1 = clock()
            idx = (self.cursor + torch.arange(n)) % self.cap
            self.obs[idx], self.act[idx], self.nobs[idx] = obs, action, nobs
            self.nstage[idx], self.term[idx] = stage, term
            if not self.drs:
                self.env_rew[idx] = nxt["reward"]
            self.cursor = (self.cursor + n) % self.cap
            self.size = min(self.cap, self.size + n)
            t2 = clock()
            if self.drs:
                self._route(nobs, stage, done)
            t3 = clock()
            obs = next_obs
            step += n
            if timing:
                t["collect"] += t1 - t0
                t["replay_extend"] += t2 - t1
                t["stage_routing"] += t3 - t2
            if step >= self.learning_starts:
                for _ in range(self.n_updates):
                    u0 = clock()
                    i = torch.randint(self.size, (self.batch,))
                    b_nobs, b_stage = self.nobs[i], self.nstage[i]
                    rew = self._reward(b_nobs, b_stage) if self.drs else self.env_rew[i]
                    u1 = clock()
                    self.loss_sum += self.sac.update(
                        self.obs[i], self.act[i], rew, b_nobs, self.term[i]
                    )
                    self.rew_sum += rew.mean()
                    u2 = clock()
                    if self.drs:
                        self._disc_step()
                    u3 = clock()
                    if timing:
                        t["replay_sample"] += u1 - u0
                        t["agent_update"] += u2 - u1
                        t["disc_step"] += u3 - u2
            if step >= next_log:  # the window's means, read once
                l0 = clock()
                self.last = {
                    "episodes": self.episodes,
                    "success": int(self.successes),
                    "acc": (self.acc_sum / max(1, self.disc_steps)).tolist(),
                    "reward": float(self.rew_sum),
                    "loss": float(self.loss_sum),
                }
                self.acc_sum.zero_(), self.rew_sum.zero_(), self.loss_sum.zero_()
                next_log += self.log_every
                stamps[step] = (time.perf_counter(), time.process_time())
                if timing:
                    t["logging"] += clock() - l0
        self.cur_obs, self.step, self.next_log = obs, step, next_log

    def run(self, measure_from: int) -> dict[str, float]:
        """The whole loop in one go: rates and pieces over the steps from ``measure_from`` on."""
        self.start(measure_from)
        self.advance(self.total)
        (w0, c0), (w1, c1) = self.stamps[measure_from], self.stamps[self.step]
        res = {"steps": self.step - measure_from, "wall": w1 - w0, "cpu": c1 - c0, **self.t}
        res["disc_steps"] = self.disc_steps
        return res


def run_hand(args: argparse.Namespace, demos: Path, drs: bool = True) -> dict[str, float]:
    loop = HandLoop(args, demos, drs=drs)
    return loop.run(args.measure_from)


# ------------------------------------------------------------------ interleaved
class _RNG:
    """A loop's own torch CPU random stream, swapped in around its windows.

    The hand-written loops run inside ``train()``'s process: without this, their draws
    would move the trainer's stream (and theirs would depend on ours).
    """

    def __init__(self) -> None:
        self.state = torch.get_rng_state()

    def __enter__(self) -> None:
        self.outer = torch.get_rng_state()
        torch.set_rng_state(self.state)

    def __exit__(self, *exc) -> None:
        self.state = torch.get_rng_state()
        torch.set_rng_state(self.outer)


def run_interleaved(
    args: argparse.Namespace, demos: Path, out: Path, names: list[str], lead: bool
) -> tuple[dict[str, list[dict[str, float]]], dict[str, HandLoop]]:
    """One ``train()`` run with the hand-written loops stepped window by window beside it.

    After each of ``train()``'s logging windows (``log_window`` returns), every
    hand-written loop in ``names`` runs its own window of the same ``--log-every`` env
    steps: the same steps as that ours window (``lead=False``) or the next one
    (``lead=True``, so that a hand window runs first), each timed on its own (wall and
    process CPU) and with its own random stream. Ours' windows are timed from the
    end of the hand windows to the end of its next ``log_window``, so neither loop's
    clock holds the other's work. Returns the measured windows (from ``--measure-from``)
    of each loop (``steps``, ``wall``, ``cpu`` and the pieces) and the hand-written loops.
    """
    import torchrl_drs.trainer as trainer

    hands, rngs = {}, {}
    for name in names:
        hands[name] = HandLoop(args, demos, drs=name == "hand")  # seeds torch itself
        hands[name].start(args.measure_from)
        rngs[name] = _RNG()
    windows: dict[str, list[dict[str, float]]] = {"ours": [], **{n: [] for n in names}}
    clock = {"wall": time.perf_counter(), "cpu": time.process_time(), "step": 0}
    orig = trainer.log_window  # AttributeError if it is gone: no silent fallback

    def log_window(state, *a, _orig=orig, **kw):
        metrics = _orig(state, *a, **kw)
        wall, cpu, step = time.perf_counter(), time.process_time(), int(state.step)
        if clock["step"] >= args.measure_from and step - clock["step"] == args.log_every:
            row = {"steps": step - clock["step"], "wall": wall - clock["wall"]}
            row["cpu"] = cpu - clock["cpu"]
            row.update({p: float(metrics[f"time/{p}_s"]) for p in PIECES})
            # whether the discriminator trained in the window (as run_ours counts it)
            row["disc_windows"] = float(
                math.isfinite(float(metrics.get("disc/accuracy_head0", math.nan)))
            )
            windows["ours"].append(row)
        target = state.next_log if lead else step  # next_log: where ours' next window ends
        for name, hand in hands.items():
            if hand.step >= min(target, hand.total):
                continue
            before, pieces = hand.step, dict(hand.t)
            w0, c0 = time.perf_counter(), time.process_time()
            with rngs[name]:
                hand.advance(target)
            w1, c1 = time.perf_counter(), time.process_time()
            if before >= args.measure_from and hand.step - before == args.log_every:
                row = {"steps": hand.step - before, "wall": w1 - w0, "cpu": c1 - c0}
                row.update({p: hand.t[p] - pieces[p] for p in PIECES})
                windows[name].append(row)
        clock.update(wall=time.perf_counter(), cpu=time.process_time(), step=step)
        return metrics

    trainer.log_window = log_window
    try:
        trainer.train(compose(args, demos, args.ours_override), out)
    finally:
        trainer.log_window = orig
    return windows, hands


def _total(rows: list[dict[str, float]]) -> dict[str, float]:
    """Windows summed into one run's totals (the shape ``run_ours`` / ``run_hand`` return)."""
    return {k: sum(r[k] for r in rows) for k in rows[0]}


# ------------------------------------------------------------------------ main
def _fmt(values: list[float], digits: int = 0) -> str:
    q1, q3 = quartiles(values)
    return f"{statistics.median(values):.{digits}f} [{q1:.{digits}f}-{q3:.{digits}f}]"


def _print_round(
    r: int, name: str, res: dict[str, float], args: argparse.Namespace, note: str = ""
) -> None:
    print(
        f"  round {r} {name:<11}: {res['steps'] / res['wall']:6.0f} env-steps/s wall, "
        f"{res['steps'] / res['cpu']:6.0f} per CPU-s over steps {args.measure_from}-"
        f"{args.measure_from + int(res['steps'])}; other jobs' load {res['load']:.2f} cores"
        + (f" ({note})" if note else ""),
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--total-steps", type=int, default=24_576)
    parser.add_argument(
        "--measure-from", type=int, default=14_336, help="a multiple of --log-every"
    )
    parser.add_argument("--log-every", type=int, default=2048)
    parser.add_argument("--disc-batch-size", type=int, default=256, help="per head and side")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--ours-override", action="append", default=[], help="an extra Hydra override for ours only"
    )
    parser.add_argument(
        "--hand-sparse",
        action="store_true",
        help="also the hand-written loop without DrS (env sparse reward, no stage buffers, no "
        "discriminator): what DrS costs even written by hand",
    )
    parser.add_argument(
        "--hand-direct-adam",
        action="store_true",
        help="the hand-written loops step their optimisers with the library's DirectAdam (as ours "
        "does) instead of torch's fused Adam: the ratio without the optimiser step's Python",
    )
    parser.add_argument(
        "--sequential",
        action="store_true",
        help="each loop a whole run of its own per round (the rounds alternate the order), "
        "instead of the hand-written loops stepped window by window inside ours' run",
    )
    args = parser.parse_args()
    if args.measure_from % args.log_every or args.measure_from >= args.total_steps:
        parser.error("--measure-from must be a multiple of --log-every below --total-steps")
    if args.total_steps % args.log_every:
        parser.error(
            f"--total-steps ({args.total_steps}) must be a multiple of --log-every "
            f"({args.log_every}): every measured window is one pair"
        )
    torch.set_num_threads(1)
    print(machine_line())
    from torchrl_drs.envs.toy.point_pick_place import make_demos

    tmp_dir = tempfile.TemporaryDirectory(prefix="loop-limit-")  # removed at exit
    tmp = Path(tmp_dir.name)
    demos = tmp / "demos.pt"
    torch.save(make_demos(100).to_dict(), demos)
    results: dict[str, list[dict[str, float]]] = {"ours": [], "hand": []}
    if args.hand_sparse:
        results["hand-sparse"] = []
    load, t_start = OtherLoad(), time.perf_counter()
    # per-window ratios of the interleaved rounds: name -> [rate of ours / rate of name]
    paired: dict[str, list[tuple[float, float]]] = {n: [] for n in results if n != "ours"}
    for r in range(args.rounds):
        if args.sequential:
            order = list(results) if r % 2 == 0 else list(results)[::-1]
            for name in order:
                gc.collect()
                run_load = OtherLoad()
                if name == "ours":
                    res = run_ours(args, demos, tmp / f"ours{r}")
                else:
                    res = run_hand(args, demos, drs=name == "hand")
                res["load"] = run_load.cores()
                results[name].append(res)
                _print_round(r, name, res, args)
            continue
        gc.collect()
        run_load = OtherLoad()
        hands = [n for n in results if n != "ours"]
        windows, loops = run_interleaved(args, demos, tmp / f"ours{r}", hands, lead=r % 2 == 1)
        cores = run_load.cores()
        for name, rows in windows.items():
            if len(rows) != len(windows["ours"]):
                raise RuntimeError(
                    f"round {r}: {len(rows)} measured windows of {name} against "
                    f"{len(windows['ours'])} of ours; they must pair one to one"
                )
            res = {**_total(rows), "load": cores}
            if name == "ours":
                res["windows"] = len(rows)
            else:
                res["disc_steps"] = loops[name].disc_steps  # the whole run's, as run_hand's
                for o, h in zip(windows["ours"], rows, strict=True):
                    paired[name].append((h["wall"] / o["wall"], h["cpu"] / o["cpu"]))
            results[name].append(res)
            _print_round(r, name, res, args, note="hand windows first" if r % 2 else "")
    elapsed = time.perf_counter() - t_start
    tmp_dir.cleanup()
    mode = "sequential runs" if args.sequential else "interleaved window by window"
    print(
        f"\npoint_pick_place_train, algo=sac_cpu, reward=drs, phase=learn, disc batch "
        f"{args.disc_batch_size}; {args.rounds} rounds ({mode}) of {args.total_steps} env steps "
        f"per loop, measured from step {args.measure_from}; other jobs' load {load.cores():.2f} "
        f"cores over {elapsed / 60:.1f} min"
    )
    for name in results:
        rs = results[name]
        print(
            f"  {name:<11} env-steps/s: wall {_fmt([x['steps'] / x['wall'] for x in rs])}, "
            f"per CPU-second {_fmt([x['steps'] / x['cpu'] for x in rs])}"
        )
    rounds = {  # per round: ours' rate / the hand loop's, wall and CPU
        n: [
            (h["wall"] / o["wall"], h["cpu"] / o["cpu"])
            for o, h in zip(results["ours"], results[n], strict=True)
        ]
        for n in results
        if n != "ours"
    }
    print(
        f"  ours/hand per round: wall {_fmt([w for w, _ in rounds['hand']], 2)}, "
        f"per CPU-second {_fmt([c for _, c in rounds['hand']], 2)}"
    )
    if not args.sequential:
        print(
            f"  ours/hand per window pair ({len(paired['hand'])} pairs of {args.log_every} env "
            f"steps): wall {_fmt([w for w, _ in paired['hand']], 2)}, per CPU-second "
            f"{_fmt([c for _, c in paired['hand']], 2)}"
        )
    if args.hand_sparse:  # what DrS costs a hand-written loop (its sparse-reward SAC alone)
        # the ratio of two ours-relative ratios: hand-sparse's wall over hand's
        hs = list(zip(rounds["hand"], rounds["hand-sparse"], strict=True))
        line = (
            f"  hand drs/sparse per round: wall {_fmt([s_ / d for (d, _), (s_, _) in hs], 2)}, "
            f"per CPU-second {_fmt([s_ / d for (_, d), (_, s_) in hs], 2)}"
        )
        if not args.sequential:
            ws = [
                s_ / d
                for (d, _), (s_, _) in zip(paired["hand"], paired["hand-sparse"], strict=True)
            ]
            line += f"; per window pair {_fmt(ws, 2)}"
        print(line)
    print("\n  ms per 1000 env steps (median over rounds)")
    print(f"    {'piece':<26} {'ours':>8} {'hand':>8} {'ours - hand':>12}")
    for piece in (*PIECES, "rest", "total"):

        def ms(x: dict[str, float], piece: str = piece) -> float:
            if piece == "total":
                v = x["wall"]
            elif piece == "rest":
                v = x["wall"] - sum(x[p] for p in PIECES)
            else:
                v = x[piece]
            return 1e6 * v / x["steps"]

        o = statistics.median(ms(x) for x in results["ours"])
        h = statistics.median(ms(x) for x in results["hand"])
        print(f"    {LABELS.get(piece, piece):<26} {o:8.1f} {h:8.1f} {o - h:12.1f}")
    windows = results["ours"][0]["windows"]
    print(
        f"  (ours: the discriminator trained in "
        f"{min(x['disc_windows'] for x in results['ours']):.0f}/{windows} measured windows; "
        f"hand: {min(x['disc_steps'] for x in results['hand'])} disc steps)"
    )
    # the headline: per round (interleaved: over the round's paired windows together)
    wall = [w for w, _ in rounds["hand"]]
    q1, q3 = quartiles(wall)
    print(f"ours/hand-written = {statistics.median(wall):.2f} (quartiles {q1:.2f}-{q3:.2f})")


if __name__ == "__main__":
    main()
