"""The one training loop of both DrS phases (reward learning and reward reuse).

``train(cfg)`` reads a composed Hydra config (see ``conf/``), builds the run's
parts with :mod:`torchrl_drs.builders` and runs, round after round:

    torchrl Collector -> SAC replay buffer (+ StageBuffers when learning a reward)
    -> :func:`update_round`: agent updates (torchrl SACLoss / DQNLoss + SoftUpdate) at
       the configured update-to-data ratio, the reward recomputed at sample time by
       StageRewardTransform, one discriminator step per update for the heads still
       training
    -> :func:`log_window` every ``log_every`` env steps: head early stop, periodic
       deterministic evaluation, metrics.csv (+ wandb / tensorboard) with the
       window's phase timings (torchrl's ``timeit``)
    -> rotated checkpoints

The learning phase (``phase=learn``) trains the discriminator and writes
``reward.pt``; the reuse phase (``phase=reuse``) loads a reward artifact,
checks it against the env, freezes it and trains a fresh agent. Everything else
is the same code.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl._utils import timeit
from torchrl.checkpoint import RunCheckpointer
from torchrl.data import ReplayBuffer

from torchrl_drs.agents import Agent, make_agent
from torchrl_drs.builders import (
    RewardLearning,
    make_checkpointer,
    make_collector,
    make_demo_sampling,
    make_env,
    make_evaluation,
    make_replay_buffer,
    make_reward,
    make_reward_learning,
    make_reward_monitor,
    observation_dim,
    restore_or_load_demos,
    save_learned_reward,
    stage_names,
    updates_per_round,
)
from torchrl_drs.config import ConfigError, validate_config
from torchrl_drs.demo_replay import DemoMixedReplay
from torchrl_drs.metrics import (
    PHASES,
    EpisodeTracker,
    Evaluation,
    LoggingWindow,
    MetricsCSV,
    WindowClock,
    evaluate,
    make_logger,
    timed,
)
from torchrl_drs.objectives import discriminator_step
from torchrl_drs.replay import replay_keys
from torchrl_drs.rundir import RunDirLock, find_intact_checkpoint, refuse_unsafe_pickles

__all__ = [
    "PHASES",
    "ConfigError",
    "EpisodeTracker",
    "MetricsCSV",
    "NonFiniteError",
    "RunState",
    "discriminator_step",
    "evaluate",
    "log_window",
    "make_env",
    "store_batch",
    "train",
    "update_round",
    "validate_config",
]


class NonFiniteError(FloatingPointError):
    """NaN or inf in observations or losses; the run stopped after a checkpoint.

    :func:`train` raises it with the step, what was not finite and where the last good
    state is checkpointed; inside the loop :func:`store_batch` and :func:`update_round`
    raise it where the value appears.

    Examples:
        >>> train(cfg)  # doctest: +SKIP
        Traceback (most recent call last):
        ...
        torchrl_drs.trainer.NonFiniteError: observation ('next', 'observation') contains NaN or inf at env step 4096; the last good state is checkpointed in .../checkpoints. Check the env's observations and the learning rates.
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded, LazyTensorStorage
        >>> from torchrl_drs.agents import SACAgent
        >>> agent = SACAgent(3, Bounded(-1.0, 1.0, shape=(2,)), hidden=8, depth=1)
        >>> rb, state = ReplayBuffer(storage=LazyTensorStorage(16)), RunState()
        >>> batch = TensorDict(observation=torch.zeros(2, 4, 3), next=TensorDict(
        ...     observation=torch.full((2, 4, 3), float("nan")), reward=torch.zeros(2, 4, 1),
        ...     done=torch.zeros(2, 4, 1, dtype=torch.bool), batch_size=[2, 4]), batch_size=[2, 4])
        >>> try:
        ...     store_batch(batch, state, agent, rb, LoggingWindow(2, ["success"]))
        ... except NonFiniteError as err:
        ...     print(err)
        observation ('next', 'observation') contains NaN or inf at env step 0
        >>> state.step, len(rb)  # nothing stored
        (0, 0)
    """


class _NonFiniteStop(NonFiniteError):
    """Raised inside the loop on a non-finite value; ``train`` checkpoints, then raises a NonFiniteError that says where."""

    def __init__(self, what: str, reason: str, hint: str = "") -> None:
        super().__init__(what)
        self.what, self.reason, self.hint = what, reason, hint


class RunState:
    """Step counters and the schedule, checkpointed with the run (component ``run_state``).

    Examples:
        >>> state = RunState()
        >>> state.step = 128
        >>> state.state_dict()
        {'step': 128, 'next_log': 0, 'next_eval': 0, 'updates': 0, 'resumes': 0}
        >>> restored = RunState()
        >>> restored.load_state_dict(state.state_dict())
        >>> restored.step
        128
    """

    def __init__(self) -> None:
        self.step = 0
        self.next_log = 0
        self.next_eval = 0
        self.updates = 0
        self.resumes = 0

    def state_dict(self) -> dict[str, int]:
        return dict(vars(self))

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        for k, v in state.items():
            setattr(self, k, int(v))


# ----------------------------------------------------------------------- the loop
#: The agent's loss entries logged per window as ``train/<key>`` (those it returns).
LOSS_KEYS = ("loss", "loss_actor", "loss_qvalue", "alpha", "entropy", "epsilon")


def store_batch(
    batch: TensorDictBase,
    state: RunState,
    agent: Agent,
    replay_buffer: ReplayBuffer,
    window: LoggingWindow,
    learning: RewardLearning | None = None,
) -> None:
    """Counts a collector batch ``[N, T]`` and stores it: replay buffer, episode tracking, stage buffers.

    Timed as the ``replay_extend``, ``logging`` and ``stage_routing`` phases. Raises
    :class:`NonFiniteError` on a non-finite observation (``train`` checkpoints the
    last good state first).

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded, LazyTensorStorage
        >>> from torchrl_drs.agents import SACAgent
        >>> agent = SACAgent(3, Bounded(-1.0, 1.0, shape=(2,)), hidden=8, depth=1)
        >>> rb, state = ReplayBuffer(storage=LazyTensorStorage(16)), RunState()
        >>> batch = TensorDict(observation=torch.zeros(2, 4, 3), next=TensorDict(
        ...     observation=torch.zeros(2, 4, 3), reward=torch.zeros(2, 4, 1),
        ...     stage=torch.zeros(2, 4, 1, dtype=torch.long),
        ...     done=torch.zeros(2, 4, 1, dtype=torch.bool), batch_size=[2, 4]), batch_size=[2, 4])
        >>> store_batch(batch, state, agent, rb, LoggingWindow(2, ["success"]))
        >>> state.step, len(rb)
        (8, 8)
    """
    if not torch.isfinite(batch["next", "observation"]).all():
        raise _NonFiniteStop(
            f"observation ('next', 'observation') contains NaN or inf at env step {state.step}",
            "last good state before non-finite values",
            " Check the env's observations and the learning rates.",
        )
    state.step += batch.numel()
    agent.set_env_steps(state.step)
    with timeit("replay_extend"):
        keys = replay_keys(getattr(agent, "loss", None), replay_buffer)
        # select, then flatten: a collector batch carries ~4x the entries stored (the
        # point task's: 129 us to reshape all of them, 35 us to select and reshape)
        rows = batch if keys is None else batch.select(*keys, strict=False)
        replay_buffer.extend(rows.reshape(-1))
    with timeit("logging"):  # the env's own reward (a learned one is applied at sample time)
        window.episodes.update(batch)
    if learning is not None:
        with timeit("stage_routing"):
            learning.route(batch)


def update_round(
    agent: Agent,
    replay_buffer: ReplayBuffer | DemoMixedReplay,
    n_updates: int,
    state: RunState,
    window: LoggingWindow,
    learning: RewardLearning | None = None,
) -> None:
    """One training round: ``n_updates`` agent updates, each followed by a discriminator step when learning.

    With ``learning.every = n`` (``reward.disc.every``, the reference's ``--disc-frequency``)
    only every ``n``-th update of the run is: updates ``n, 2n, ...``, counted in
    ``state.updates`` across rounds and resumes.

    ``replay_buffer`` is the agent's buffer or, with ``algo.demo_ratio``, a
    :class:`~torchrl_drs.demo_replay.DemoMixedReplay` over it. Records in ``window``
    the sampled (training) reward of every update (the agent's rows; the demo rows'
    as ``train/sampled_reward_demo``), the active heads' accuracies of every discriminator step and the last update's
    :data:`LOSS_KEYS`. Timed as the ``replay_sample``, ``agent_update`` and
    ``disc_step`` phases. Raises :class:`NonFiniteError` on a non-finite loss: no step
    is taken on one (an agent with ``check_finite``, and the discriminator, skip it on
    the device and are read back once at the end of the round, not once per update),
    and ``train`` checkpoints the last good state first.

    Examples:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded, LazyTensorStorage
        >>> from torchrl_drs.agents import SACAgent
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(16), batch_size=4)
        >>> _ = rb.extend(TensorDict(observation=torch.randn(16, 3), action=torch.rand(16, 2),
        ...     next=TensorDict(observation=torch.randn(16, 3), reward=torch.zeros(16, 1),
        ...         done=torch.zeros(16, 1, dtype=torch.bool),
        ...         terminated=torch.zeros(16, 1, dtype=torch.bool), batch_size=[16]),
        ...     batch_size=[16]))
        >>> agent = SACAgent(3, Bounded(-1.0, 1.0, shape=(2,)), hidden=8, depth=1)
        >>> state, window = RunState(), LoggingWindow(1, ["success"])
        >>> update_round(agent, rb, 2, state, window)
        >>> state.updates, len(window.values["train/sampled_reward"]), "train/loss_qvalue" in window.values
        (2, 2, True)
    """
    out = None
    for _ in range(n_updates):
        with timeit("replay_sample"):
            sample = replay_buffer.sample()
        with timeit("agent_update"):
            try:
                out = agent.update(sample)  # never steps on a non-finite loss
            except FloatingPointError as err:
                raise _NonFiniteStop(
                    f"{err} at env step {state.step} (update {state.updates})",
                    "last good state before non-finite losses",
                    " Lower the learning rates or check the rewards.",
                ) from err
        state.updates += 1
        reward = sample["next", "reward"]  # read per window
        if isinstance(replay_buffer, DemoMixedReplay):  # the agent's rows, then the demos'
            n_demo = replay_buffer.demo_buffer.batch_size
            window.add("train/sampled_reward_demo", reward[-n_demo:].mean())
            reward = reward[:-n_demo]
        window.add("train/sampled_reward", reward.mean())
        # the reference's --disc-frequency: a step after updates every, 2 * every, ... (1-based)
        if learning is not None and state.updates % learning.every == 0:
            with timeit("disc_step"):
                try:
                    learning.step(window.add)
                except FloatingPointError as err:
                    raise _NonFiniteStop(
                        f"{err} at env step {state.step}",
                        "last good state before a non-finite discriminator loss",
                    ) from err
    # non-finite losses skipped their steps on the device; read back once per round
    try:
        if (check := getattr(agent, "check_finite", None)) is not None:
            check()
    except FloatingPointError as err:
        raise _NonFiniteStop(
            f"{err}, in the updates up to env step {state.step} (update {state.updates})",
            "last good state before non-finite losses",
            " Lower the learning rates or check the rewards.",
        ) from err
    if learning is not None and (check := getattr(learning, "check_finite", None)) is not None:
        try:
            check()
        except FloatingPointError as err:
            raise _NonFiniteStop(
                f"discriminator: {err}, in the steps up to env step {state.step}",
                "last good state before a non-finite discriminator loss",
            ) from err
    for key in LOSS_KEYS if out is not None else ():
        if key in out.keys():
            window.add(f"train/{key}", out[key])


def log_window(
    state: RunState,
    window: LoggingWindow,
    writers: Sequence[Any],
    log_every: int,
    learning: RewardLearning | None = None,
    evaluation: Evaluation | None = None,
    monitor: Any = None,
) -> dict[str, float]:
    """Ends a logging window: its metrics, as one row to each of ``writers`` (``log_metrics(metrics, step)``).

    The row holds the window's means and finished episodes
    (:meth:`~torchrl_drs.metrics.LoggingWindow.pop_metrics`), head early stop
    (``learning``: judged here, per window), a frozen reward's saturation
    (``monitor``, a :class:`~torchrl_drs.diagnostics.FrozenRewardMonitor`), an
    evaluation when one is due, the
    env-step rates and the ``time/<phase>_s`` of :data:`~torchrl_drs.metrics.PHASES`.
    Schedules the next window; returns the row's metrics.

    Examples:
        >>> import tempfile
        >>> state, window = RunState(), LoggingWindow(num_envs=2, names=["success"])
        >>> state.step = 64
        >>> window.add("train/loss", 1.0)
        >>> csv_log = MetricsCSV(Path(tempfile.mkdtemp()) / "metrics.csv")
        >>> m = log_window(state, window, [csv_log], log_every=64)
        >>> m["train/loss"], state.next_log, "time/collect_s" in m
        (1.0, 64, True)
    """
    with timeit("logging"):
        metrics = window.pop_metrics()
        if learning is not None:
            metrics.update(learning.end_window(metrics))
        if monitor is not None:
            metrics.update(monitor.end_window(metrics))
    if evaluation is not None and evaluation.every and state.step >= state.next_eval:
        metrics.update(evaluation())
        state.next_eval += evaluation.every
    metrics.update(window.clock.lap(state.step))
    with timeit("logging"):
        for writer in writers:
            writer.log_metrics(metrics, step=state.step)
    state.next_log += log_every
    return metrics


# ------------------------------------------------------------------------ helpers
def _setup_process(cfg: DictConfig) -> None:
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # per-storage / checkpoint INFO lines
    # torch is already loaded here (the package imports it), so OMP_NUM_THREADS would be
    # read too late; set_num_threads sets torch's intra-op (OpenMP) pool directly.
    torch.set_num_threads(int(cfg.get("threads", 1)))
    timeit.erase()  # phases of an earlier train() in this process


def _prepare_run_dir(
    cfg: DictConfig, run_dir: str | os.PathLike | None
) -> tuple[Path, Path | None, RunDirLock]:
    """The run directory (Hydra's, or the cwd, by default), locked, with ``config.yaml``; the checkpoint to resume.

    The resumed checkpoint is the newest one that verifies against its manifest
    (damaged ones are skipped with a warning; none intact is an error), and it must
    hold no pickle that would import code (:func:`~torchrl_drs.rundir.refuse_unsafe_pickles`).
    """
    if run_dir is None:
        try:
            from hydra.core.hydra_config import HydraConfig

            run_dir = HydraConfig.get().runtime.output_dir
        except ValueError:
            run_dir = os.getcwd()
    path = Path(run_dir)
    lock = RunDirLock(path).acquire()  # before anything in the directory is written
    try:
        ckpt_dir, resume_path = path / "checkpoints", None
        if cfg.get("resume"):
            resume_path = find_intact_checkpoint(ckpt_dir) if ckpt_dir.is_dir() else None
            if resume_path is None:
                print(
                    f"[drs] resume=true but {ckpt_dir} has no checkpoint: starting from scratch",
                    file=sys.stderr,
                )
            else:
                refuse_unsafe_pickles(resume_path)
        OmegaConf.save(cfg, path / "config.yaml", resolve=True)
    except BaseException:
        lock.release()
        raise
    return path, resume_path, lock


def _checkpoint_now(checkpointer: RunCheckpointer, step: int, reason: str) -> None:
    path = checkpointer.save(step, force=True)
    print(f"[drs] checkpoint at step {step} ({reason}): {path}", file=sys.stderr)


#: Signals that make a run checkpoint, then stop: SIGTERM (a kill, SLURM preemption) and,
#: where the platform has it, SIGUSR2 (submitit's timeout / preemption signal, SLURM's
#: ``--signal``). The handlers they had before come back when the loop ends, so a job
#: runner (e.g. submitit's requeue) can act on the stop after the checkpoint is written.
STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, name) for name in ("SIGTERM", "SIGUSR2") if hasattr(signal, name)
)


@contextlib.contextmanager
def _sigterm_flag() -> Iterator[dict[str, Any]]:
    """A stop signal (:data:`STOP_SIGNALS`) sets ``flag["set"]`` and ``flag["name"]``: the loop checkpoints, then stops."""
    flag: dict[str, Any] = {"set": False, "name": "SIGTERM"}

    def handler(signum: int, _frame: Any) -> None:
        flag.update(set=True, name=signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield flag
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _note_gpu_sized_on_cpu(
    cfg: DictConfig,
    device: torch.device,
    state: RunState,
    metrics: Mapping[str, float],
    window_start: int,
) -> bool:
    """One line when a GPU-sized algo (``algo.sized_for: gpu``) runs on a CPU; True once judged.

    Judged on the first window that began at or after ``learning_starts``: earlier
    windows hold start-up, the step-0 evaluation and no updates, so their rate says
    nothing about the run's pace (a 16-step first window once predicted 76 h for a
    run that took 1.5 h).
    """
    if device.type != "cpu" or cfg.algo.get("sized_for") != "gpu":
        return True
    if window_start < cfg.algo.collector.learning_starts:
        return False
    rate = metrics.get("time/window_env_steps_per_s", float("nan"))
    hours = (cfg.total_steps - state.step) / max(rate, 1e-9) / 3600
    print(
        f"[drs] note: algo={cfg.algo.name} is sized for a GPU; on this CPU env steps "
        f"{window_start}-{state.step} (updates included) ran at {rate:.0f} env steps/s, so the remaining {cfg.total_steps - state.step} of "
        f"total_steps={cfg.total_steps} would take about {hours:.1f} h. On a CPU, use algo=sac_cpu "
        "(sized for the pure-torch tasks) or shrink this one (algo.replay.batch_size=256 "
        "algo.agent.hidden=128 algo.agent.depth=2). The run goes on as configured.",
        file=sys.stderr,
    )
    return True


def _progress_bar(cfg: DictConfig, state: RunState) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=cfg.total_steps,
        initial=state.step,
        unit="step",
        dynamic_ncols=True,
        mininterval=2.0,
        disable=not cfg.get("progress", True),
    )


def _progress_text(last: Mapping[str, float], names: list[str], rate: bool = True) -> str:
    """The bar's postfix: the run's rate so far (``rate=False``: left out, e.g. after the
    first row, logged before any update, where it would read ~0), the window's reach rates
    and the last evaluation.

    Examples:
        >>> _progress_text({"time/env_steps_per_s": 812.4, "train/success_rate": 0.5,
        ...                 "train/reach_grasped": 0.75}, ["grasped", "success"])
        '812 steps/s success=0.50 grasped=0.75'
        >>> _progress_text({"time/env_steps_per_s": 0.9}, ["success"], rate=False)
        'success=nan'
    """
    nan = float("nan")
    text = f"{last['time/env_steps_per_s']:.0f} steps/s " if rate else ""
    text += f"success={last.get('train/success_rate', nan):.2f} "
    text += " ".join(f"{n}={last.get(f'train/reach_{n}', nan):.2f}" for n in names[:-1])
    text = text.rstrip()
    return text + (f" eval={last['eval/success_rate']:.2f}" if "eval/success_rate" in last else "")


# -------------------------------------------------------------------------- train
def train(cfg: DictConfig, run_dir: str | os.PathLike | None = None) -> dict[str, float]:
    """Runs one phase as configured; returns the final metrics.

    Args:
        cfg: the composed config (``conf/learn.yaml`` or ``conf/reuse.yaml`` + overrides).
        run_dir: where the run writes; defaults to Hydra's run directory (or the cwd).

    Examples:
        >>> from hydra import compose, initialize_config_module
        >>> with initialize_config_module("torchrl_drs.conf", version_base=None):
        ...     cfg = compose("learn", ["task=navigation_train", "algo=dqn", "total_steps=2000"])
        >>> train(cfg, "outputs/example")["step"]  # doctest: +SKIP
        2000.0
    """
    validate_config(cfg)
    _setup_process(cfg)
    run_dir, resume_path, lock = _prepare_run_dir(cfg, run_dir)
    try:  # the lock is held for the run's life (the OS drops it if the process dies)
        return _train(cfg, run_dir, resume_path)
    finally:
        lock.release()


def _train(cfg: DictConfig, run_dir: Path, resume_path: Path | None) -> dict[str, float]:
    """:func:`train` in a prepared, locked run directory."""
    torch.manual_seed(cfg.seed)

    # the build order is the order of draws from torch's RNG: part of a seeded run
    env = make_env(cfg, cfg.algo.collector.num_envs, seed=cfg.seed)
    # device=null: where the env's outputs are (e.g. a ManiSkill GPU simulation's CUDA)
    device = torch.device(cfg.device) if cfg.get("device") else (env.device or torch.device("cpu"))
    reward = make_reward(cfg, env, device)
    agent = make_agent(
        cfg.algo, observation_dim(env), env.action_spec_unbatched, device, cfg.total_steps
    )
    replay_buffer = make_replay_buffer(cfg, reward, device, resume_path)
    learning = make_reward_learning(cfg, reward, device)
    monitor = make_reward_monitor(cfg, reward, replay_buffer)
    state = RunState()
    checkpointer = make_checkpointer(
        cfg, run_dir / "checkpoints", agent, replay_buffer, state, learning, resume_path
    )
    restore_or_load_demos(cfg, checkpointer, state, env, learning, device)
    sampling = make_demo_sampling(cfg, env, agent, replay_buffer, reward)  # algo.demo_ratio
    metrics_csv = MetricsCSV(
        run_dir / "metrics.csv", resume_step=state.step if resume_path else None
    )
    writers = [metrics_csv, *filter(None, [make_logger(cfg, run_dir)])]
    evaluation = make_evaluation(cfg, agent.policy)
    if state.step >= cfg.total_steps:
        print(f"[drs] nothing to do: the run already reached total_steps={cfg.total_steps}")
    collector = make_collector(cfg, env, agent, state.step)
    # the collector acts with the agent's own policy module (make_collector): its
    # weights are the trained ones already, and torchrl's update_policy_weights_()
    # would cost ~0.3 ms a round for nothing (measured on the point task's loop)
    sync_weights = collector.policy is not agent.policy
    n_updates, log_every = updates_per_round(cfg), int(cfg.get("log_every", 10_000))
    learning_starts = int(cfg.algo.collector.learning_starts)  # read once: ~40 us a read
    window = LoggingWindow(cfg.algo.collector.num_envs, stage_names(cfg), state.step)
    bar, last, noted = _progress_bar(cfg, state), {}, False

    try:
        with _sigterm_flag() as sigterm:
            for batch in timed("collect", collector) if state.step < cfg.total_steps else ():
                store_batch(batch, state, agent, replay_buffer, window, learning)
                if state.step >= learning_starts:
                    update_round(agent, sampling, n_updates, state, window, learning)
                if sync_weights:
                    collector.update_policy_weights_()
                bar.update(batch.numel())
                if state.step >= state.next_log:
                    window_start = window.clock.steps_at_window
                    row = log_window(
                        state, window, writers, log_every, learning, evaluation, monitor
                    )
                    last.update(row)
                    noted = noted or _note_gpu_sized_on_cpu(cfg, device, state, last, window_start)
                    # the first row (at the first batch) has no rate worth showing yet
                    has_rate = state.step - window_start >= min(log_every, cfg.total_steps) // 2
                    bar.set_postfix_str(
                        _progress_text(last, window.names, rate=has_rate), refresh=False
                    )
                checkpointer.save(state.step)
                if sigterm["set"]:
                    _checkpoint_now(checkpointer, state.step, sigterm["name"])
                    break
    except _NonFiniteStop as err:
        _checkpoint_now(checkpointer, state.step, err.reason)
        raise NonFiniteError(
            f"{err.what}; the last good state is checkpointed in "
            f"{run_dir / 'checkpoints'}.{err.hint}"
        ) from err.__cause__
    finally:
        bar.close()
        collector.shutdown()

    final = (
        {}
        if sigterm["set"]
        else _finish(cfg, run_dir, checkpointer, state, evaluation, metrics_csv, learning)
    )
    stopped = sigterm["name"] if sigterm["set"] else None
    _print_summary(cfg, run_dir, state, window.clock, final, stopped=stopped)
    env.close()
    if evaluation is not None:
        evaluation.env.close()
    return {**last, **final, "step": float(state.step)}


def _finish(
    cfg: DictConfig,
    run_dir: Path,
    checkpointer: RunCheckpointer,
    state: RunState,
    evaluation: Evaluation | None,
    metrics_csv: MetricsCSV,
    learning: RewardLearning | None,
) -> dict[str, float]:
    """The end of a run that was not stopped: final evaluation, last checkpoint, reward artifact."""
    final: dict[str, float] = {}
    if evaluation is not None:
        final = evaluation()
        metrics_csv.log(state.step, final)
    checkpointer.save(state.step, force=True)
    if learning is not None:
        path = save_learned_reward(cfg, learning.discriminator, run_dir / "reward.pt", state.step)
        print(f"[drs] reward artifact: {path}")
    return final


def _print_summary(
    cfg: DictConfig,
    run_dir: Path,
    state: RunState,
    clock: WindowClock,
    final: Mapping[str, float],
    stopped: str | None,
) -> None:
    summary = f"[drs] {f'stopped by {stopped}' if stopped else 'done'}: {state.step} env steps, {clock.elapsed():.0f} s wall"
    if stopped:
        summary += f"; continue with the same hydra.run.dir and resume=true ({run_dir})"
    if "eval/success_rate" in final:
        summary += f", final eval success {final['eval/success_rate']:.2f} over {cfg.eval.episodes} episodes"
    print(summary)
