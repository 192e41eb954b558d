"""Where the replay sample's time goes inside ``train()``: ours' ``rb.sample()`` vs a flat sample, call by call.

``bench_loop_limit.py`` puts ours' replay sample (with its sample-time DrS reward) at
about twice the hand-written loop's. This script says which part of it: it runs the
same DrS learning loop (``bench_loop_limit.compose``: ``task=point_pick_place_train``,
``algo=sac_cpu``, ``reward=drs``, ``phase=learn``, 100 scripted demos, one torch
thread) through ``torchrl_drs.trainer.train`` with ``perf_counter`` wrappers around the
pieces of the sample, and, at every update, takes a flat sample of the same batch size
over the same storage and discriminator right beside ours (alternately just before and
just after it, so that neither always runs on the warmer cache):

- ``ours``: ``ReplayBuffer.sample`` (torchrl's sampling machinery: locks, sample
  counters, the unlock and dispatch contexts, decorators), around
  ``RandomSampler.sample`` (the index draw), ``GatherStorage.get`` (the gather) and the
  transform's call chain (``Compose.forward`` -> ``StageRewardTransform``) around
  ``stage_reward`` (the reward's own ops);
- ``flat``: ``torch.randint`` over the filled rows, one ``index_select`` per stored
  entry, and the hand-written loop's reward formula over the same stacked heads.

The flat sample draws its indices from a generator of its own, so the run's random
stream, and so the run, is the one ``train()`` makes alone (``tests/test_bench_replay_sample.py``).
Only the updates of rounds after ``--measure-from`` env steps are counted (the
discriminator trains throughout them). Printed: µs per call of each piece, median
[quartiles] over the measured logging windows, and ours - flat; the last line is exactly
``ours/flat = X.XX (quartiles A-B)``, the whole sample's per-window ratio.

Usage (about 1 minute)::

    OMP_NUM_THREADS=1 python benchmarks/bench_replay_sample.py
    OMP_NUM_THREADS=1 python benchmarks/bench_replay_sample.py --total-steps 49152

This is a script, not a test: it asserts nothing about speed.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import tempfile
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from _timing import OtherLoad, machine_line, quartiles
from torchrl.data import ReplayBuffer

#: (key, label) of the rows printed, ours' pieces then the flat sample's
OURS = (
    ("ours", "ours: ReplayBuffer.sample, whole"),
    ("sampler", "  index draw (RandomSampler.sample)"),
    ("gather", "  gather (GatherStorage.get)"),
    ("transform", "  transform calls (Compose -> StageRewardTransform)"),
    ("reward", "    reward ops (stage_reward)"),
)
FLAT = (
    ("flat", "flat: whole"),
    ("flat_gather", "  randint + index_select per entry"),
    ("flat_reward", "  reward formula"),
)


def flat_sample(
    replay_buffer: ReplayBuffer, discriminator: Any, batch_size: int, generator: torch.Generator
) -> tuple[dict[Any, torch.Tensor], torch.Tensor, float, float]:
    """The same batch written flat: its rows, its DrS reward, and the two pieces' seconds.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_drs import StageDiscriminator
        >>> from torchrl_drs.replay import GatherStorage
        >>> rb = ReplayBuffer(storage=GatherStorage(10))
        >>> _ = rb.extend(TensorDict(next=TensorDict(observation=torch.zeros(4, 3),
        ...     stage=torch.tensor([[0], [1], [2], [2]]), batch_size=[4]), batch_size=[4]))
        >>> rows, reward, _, _ = flat_sample(rb, StageDiscriminator(3, 2), 5, torch.Generator())
        >>> reward.shape, sorted(rows)
        (torch.Size([5, 1]), [('next', 'observation'), ('next', 'stage')])
    """
    clock = time.perf_counter
    t0 = clock()
    storage = replay_buffer.storage
    filled, data = len(storage), storage._storage
    index = torch.randint(filled, (batch_size,), generator=generator, device=storage.device)
    rows = {k: v[:filled].index_select(0, index) for k, v in data.items(True, True)}
    t1 = clock()
    obs, stage = rows[("next", "observation")], rows[("next", "stage")].squeeze(-1)
    n = discriminator.n_stages
    with torch.no_grad():
        w1, b1, w2, b2 = discriminator.stacked()
        h = torch.sigmoid(torch.einsum("...d,khd->...kh", obs, w1) + b1)
        h = torch.tanh((h * w2.squeeze(1)).sum(-1) + b2.squeeze(-1)) * discriminator.trained
    h = torch.cat([h, h.new_zeros(h.shape[0], 1)], -1).gather(-1, stage[:, None])
    reward = (3.0 * stage[:, None] + h) / (3.0 * n) - 2.0
    return rows, reward, t1 - t0, clock() - t1


@contextlib.contextmanager
def instrumented(measure_from: int, log_every: int) -> Iterator[dict[int, dict[str, list[float]]]]:
    """Wraps the sample's pieces and the trainer's update rounds; yields seconds per call by window.

    ``calls[window][piece]`` lists each measured call's seconds; ``window`` is the
    logging window of the update round (``(state.step - 1) // log_every``: the rounds after
    ``measure_from`` up to the next multiple of ``log_every`` are one window). A piece counts
    only inside a sample of a replay buffer with a :class:`StageRewardTransform` (the
    agent's), so the stage buffers' own sampling and the env's transforms are left out.

    Examples:
        >>> with instrumented(measure_from=4096, log_every=1024) as calls:  # doctest: +SKIP
        ...     train(cfg, run_dir)
        >>> sorted(calls[4])  # doctest: +SKIP
        ['flat', 'flat_gather', 'flat_reward', 'gather', 'ours', 'reward', 'sampler', 'transform']
    """
    from torchrl.data.replay_buffers.samplers import RandomSampler
    from torchrl.envs.transforms import Compose

    import torchrl_drs.trainer as trainer
    from torchrl_drs.replay import GatherStorage
    from torchrl_drs.reward import StageRewardTransform

    calls: dict[int, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    # the window being measured, and whether ours' sample is running (pieces count only then)
    now: dict[str, Any] = {"window": None, "updates": 0, "in_sample": False}
    generator = torch.Generator().manual_seed(0)
    clock = time.perf_counter
    saved: list[tuple[Any, str, Any]] = []

    def patch(owner: Any, name: str, new: Any) -> None:
        saved.append((owner, name, getattr(owner, name)))
        setattr(owner, name, new)

    def timed(owner: Any, name: str, piece: str) -> None:
        original = getattr(owner, name)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            out = original(*args, **kwargs)
            if now["in_sample"]:
                calls[now["window"]][piece].append(clock() - t0)
            return out

        patch(owner, name, wrapper)

    for owner, name, piece in (
        (RandomSampler, "sample", "sampler"),
        (GatherStorage, "get", "gather"),
        (Compose, "forward", "transform"),
        (StageRewardTransform, "_reward", "reward"),
    ):
        timed(owner, name, piece)
    original_sample = ReplayBuffer.sample

    def sample(self: Any, *args: Any, **kwargs: Any) -> Any:
        window = now["window"]
        transforms = [t for t in self.transform if isinstance(t, StageRewardTransform)]
        if window is None or not transforms:
            return original_sample(self, *args, **kwargs)
        now["updates"] += 1
        flat_first = now["updates"] % 2 == 0

        def flat() -> None:
            _, _, gather, reward = flat_sample(
                self, transforms[0].discriminator, self._batch_size, generator
            )
            calls[window]["flat_gather"].append(gather)
            calls[window]["flat_reward"].append(reward)
            calls[window]["flat"].append(gather + reward)

        if flat_first:
            flat()
        now["in_sample"] = True
        try:
            t0 = clock()
            out = original_sample(self, *args, **kwargs)
            calls[window]["ours"].append(clock() - t0)
        finally:
            now["in_sample"] = False
        if not flat_first:
            flat()
        return out

    patch(ReplayBuffer, "sample", sample)
    original_round = trainer.update_round

    def update_round(
        agent: Any, replay_buffer: Any, n_updates: int, state: Any, *args: Any, **kwargs: Any
    ) -> None:
        # the round that ends a window at a multiple of log_every belongs to that window
        now["window"] = (state.step - 1) // log_every if state.step > measure_from else None
        try:
            original_round(agent, replay_buffer, n_updates, state, *args, **kwargs)
        finally:
            now["window"] = None

    patch(trainer, "update_round", update_round)
    try:
        yield calls
    finally:
        for owner, name, value in reversed(saved):
            setattr(owner, name, value)


def per_window(calls: dict[int, dict[str, list[float]]], piece: str) -> list[float]:
    """µs per call of ``piece``, one mean per window that has calls of it.

    Examples:
        >>> [round(x, 6) for x in per_window({4: {"ours": [1e-4, 3e-4]}, 5: {"ours": [2e-4]}}, "ours")]
        [200.0, 200.0]
    """
    return [1e6 * statistics.fmean(w[piece]) for w in calls.values() if w.get(piece)]


def _print_row(label: str, values: list[float]) -> None:
    lo, hi = quartiles(values)
    print(f"  {label:58s} {statistics.median(values):8.1f} [{lo:.1f}-{hi:.1f}]")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--total-steps", type=int, default=24_576)
    parser.add_argument("--measure-from", type=int, default=14_336)
    parser.add_argument("--log-every", type=int, default=2048)
    parser.add_argument("--disc-batch-size", type=int, default=256, help="per head and side")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.measure_from >= args.total_steps:
        parser.error("--measure-from must be below --total-steps")
    args.ours_override = []
    torch.set_num_threads(1)
    print(machine_line())
    import bench_loop_limit

    from torchrl_drs.envs.toy.point_pick_place import make_demos
    from torchrl_drs.trainer import train

    with tempfile.TemporaryDirectory(prefix="replay-sample-") as tmp:
        demos = Path(tmp) / "demos.pt"
        torch.save(make_demos(100).to_dict(), demos)
        cfg = bench_loop_limit.compose(args, demos)
        load = OtherLoad()
        with instrumented(args.measure_from, args.log_every) as calls:
            train(cfg, Path(tmp) / "run")
        cores = load.cores()
    n_calls = sum(len(w.get("ours", [])) for w in calls.values())
    if not n_calls:
        raise SystemExit("no measured sample: raise --total-steps or lower --measure-from")
    print(
        f"\npoint_pick_place_train, algo=sac_cpu, reward=drs, phase=learn, batch "
        f"{cfg.algo.replay.batch_size}: {n_calls} samples in {len(calls)} windows from step "
        f"{args.measure_from}; other jobs' load {cores:.2f} cores\n"
    )
    print("  µs per call, median [quartiles] over windows")
    rows = {k: per_window(calls, k) for k, _ in OURS + FLAT}
    for key, label in OURS + FLAT:
        _print_row(label, rows[key])
    # ours - flat per window: where the whole sample's difference sits
    ours, flat = rows["ours"], rows["flat"]
    sampler, gather, transform, reward = (
        rows[k] for k in ("sampler", "gather", "transform", "reward")
    )
    print("\n  ours - flat, µs per call, median [quartiles] over windows")
    for label, diff in (
        ("whole sample", [o - f for o, f in zip(ours, flat, strict=True)]),
        ("reward ops", [r - f for r, f in zip(reward, rows["flat_reward"], strict=True)]),
        (
            "index draw + gather",
            [s + g - f for s, g, f in zip(sampler, gather, rows["flat_gather"], strict=True)],
        ),
        (
            "transform calls around the reward",
            [t - r for t, r in zip(transform, reward, strict=True)],
        ),
        (
            "torchrl's sampling around them",
            [o - s - g - t for o, s, g, t in zip(ours, sampler, gather, transform, strict=True)],
        ),
    ):
        _print_row(label, diff)
    ratios = [o / f for o, f in zip(rows["ours"], rows["flat"], strict=True)]
    lo, hi = quartiles(ratios)
    print(f"ours/flat = {statistics.median(ratios):.2f} (quartiles {lo:.2f}-{hi:.2f})")


if __name__ == "__main__":
    main()
