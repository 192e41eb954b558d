"""What a run measures and writes: episode stages and returns, evaluation, phase timings, metrics.csv.

The per-phase timings use torchrl's :class:`~torchrl._utils.timeit` registry:
the loop wraps each phase in ``with timeit(<phase>):`` (the names are
:data:`PHASES`), and :meth:`WindowClock.lap` turns the seconds spent in each
since the previous lap into ``time/<phase>_s`` metrics, then erases the registry.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl._utils import timeit
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_drs.config import config_error
from torchrl_drs.rollouts import rollout_first_episodes

__all__ = [
    "PHASES",
    "EpisodeTracker",
    "Evaluation",
    "LoggingWindow",
    "MetricsCSV",
    "WindowClock",
    "evaluate",
    "make_logger",
    "reach_metrics",
    "timed",
]

#: The timeit phases of the training loop, each logged per window as ``time/<phase>_s``:
#: ``collect`` (the collector's env steps, resets and policy inference), ``replay_extend``,
#: ``stage_routing`` (stage buffers + early-stop counts; learning phase only),
#: ``replay_sample`` (with the sample-time reward), ``agent_update`` (one SAC / DQN update),
#: ``disc_step`` (a discriminator step and its accuracy reads; learning phase only),
#: ``eval`` and ``logging`` (episode bookkeeping per round, the window's metrics and writes).
PHASES = (
    "collect",
    "replay_extend",
    "stage_routing",
    "replay_sample",
    "agent_update",
    "disc_step",
    "eval",
    "logging",
)

T = TypeVar("T")

#: what :func:`evaluate` reads of its rollouts
_EVAL_KEYS = (("next", "stage"), ("next", "reward"), ("next", "episode_return"))


def timed(phase: str, iterable: Iterable[T]) -> Iterator[T]:
    """Yields the items of ``iterable``, each ``next`` timed as the timeit phase ``phase``.

    Examples:
        >>> from torchrl._utils import timeit
        >>> timeit.erase()
        >>> list(timed("collect", range(3)))
        [0, 1, 2]
        >>> timeit._REG["collect"][2]  # calls: three items, then the end
        4
    """
    iterator = iter(iterable)
    end = object()
    while True:
        with timeit(phase):
            item = next(iterator, end)
        if item is end:
            return
        yield item


class WindowClock:
    """Env-step rates and the timeit phases of each logging window.

    Examples:
        >>> timeit.erase()
        >>> clock = WindowClock(step=0)
        >>> with timeit("collect"):
        ...     pass
        >>> lap = clock.lap(step=100)
        >>> sorted(lap)[:3]
        ['time/agent_update_s', 'time/collect_s', 'time/disc_step_s']
        >>> lap["time/agent_update_s"], lap["time/window_env_steps_per_s"] > 0
        (0.0, True)
        >>> lap["time/window_env_steps_per_cpu_s"] > 0  # per second of this process's CPU
        True
    """

    def __init__(self, step: int) -> None:
        self.t_start = self.t_window = time.perf_counter()
        self.cpu_window = time.process_time()
        self.steps_at_start = self.steps_at_window = step

    def elapsed(self) -> float:
        """Seconds since the clock started."""
        return time.perf_counter() - self.t_start

    def lap(self, step: int) -> dict[str, float]:
        """Ends a window at ``step``: its rates and ``time/<phase>_s`` for every phase of :data:`PHASES`.

        ``time/env_steps_per_s`` counts since this process started (a resumed run
        restarts it), ``time/window_env_steps_per_s`` over this window alone, and
        ``time/window_env_steps_per_cpu_s`` per second of this process's CPU time in the
        window (all threads; what a run costs, whatever other jobs share the machine).
        A phase counts in the window in which it ends (so a window's csv write counts
        in the next one); the timeit registry is erased.
        """
        now, cpu = time.perf_counter(), time.process_time()
        spent = timeit.todict(percall=False)
        timeit.erase()
        steps = step - self.steps_at_window
        out = {
            "time/env_steps_per_s": (step - self.steps_at_start) / max(now - self.t_start, 1e-9),
            "time/window_env_steps_per_s": steps / max(now - self.t_window, 1e-9),
            "time/window_env_steps_per_cpu_s": steps / max(cpu - self.cpu_window, 1e-9),
            **{f"time/{phase}_s": spent.get(phase, 0.0) for phase in PHASES},
        }
        self.t_window, self.cpu_window, self.steps_at_window = now, cpu, step
        return out


class LoggingWindow:
    """What one logging window accumulates: per-update values, the finished episodes, the clock.

    Examples:
        >>> window = LoggingWindow(num_envs=2, names=["success"])
        >>> window.add("train/loss", 1.0)
        >>> window.add("train/loss", 3.0)
        >>> window.pop_metrics()  # no episode finished yet
        {'train/loss': 2.0}
        >>> window.values
        {}
    """

    def __init__(self, num_envs: int, names: list[str], step: int = 0) -> None:
        self.values: dict[str, list[float | torch.Tensor]] = {}
        self.episodes = EpisodeTracker(num_envs)
        self.clock = WindowClock(step)
        self.names = names

    def add(self, key: str, value: float | torch.Tensor) -> None:
        """Records one value of ``key`` (the window logs the mean; NaN values are left out).

        A tensor stays where it is (a GPU value is not read back per update): the
        window reads each key once, in :meth:`pop_metrics`.
        """
        if isinstance(value, torch.Tensor):
            value = value.detach()
        self.values.setdefault(key, []).append(value)

    def pop_metrics(self) -> dict[str, float]:
        """The means of the recorded values and the finished episodes' reach and return; starts afresh."""
        highest, returns = self.episodes.pop()
        metrics = {}
        for key, values in self.values.items():
            tensors = [torch.as_tensor(v) for v in values]
            # on the values' own device, then one read per key (not one copy per value)
            device = next((t.device for t in tensors if t.device.type != "cpu"), None)
            stacked = torch.stack([t.to(device or "cpu", torch.float64) for t in tensors])
            mean = torch.nanmean(stacked).item()
            if not math.isnan(mean):  # all NaN: e.g. a head that was never active
                metrics[key] = mean
        self.values.clear()
        metrics.update(reach_metrics("train", highest, self.names))
        if returns.numel():
            metrics["train/return"] = returns.mean().item()
        if (env_returns := self.episodes.pop_env_returns()).numel():
            metrics["train/env_return"] = env_returns.mean().item()
        return metrics


class EpisodeTracker:
    """Highest stage and return of every episode, from collector batches ``[N, T]`` (batched over envs).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> tracker = EpisodeTracker(num_envs=1)
        >>> td = TensorDict(next=TensorDict(stage=torch.tensor([[[0], [2], [1]]]),
        ...     done=torch.tensor([[[False], [False], [True]]]), reward=torch.ones(1, 3, 1),
        ...     batch_size=[1, 3]), batch_size=[1, 3])
        >>> tracker.update(td)
        >>> tracker.pop()
        (tensor([2]), tensor([3.]))
    """

    def __init__(self, num_envs: int) -> None:
        self._max = torch.zeros(num_envs, dtype=torch.long)
        self._ret = torch.zeros(num_envs)
        self._done_max: list[torch.Tensor] = []
        self._done_ret: list[torch.Tensor] = []
        self._done_env_ret: list[torch.Tensor] = []  # the env's own episode_return, if any

    def update(self, batch: TensorDictBase) -> None:
        """Adds a collector batch ``[N, T]``: per-env running maxima and returns, episodes that ended."""
        stage = batch["next", "stage"].squeeze(-1).long().cpu()
        done = batch["next", "done"].squeeze(-1).cpu()
        rew = batch["next", "reward"].squeeze(-1).float().cpu()
        env_ret = batch.get(("next", "episode_return"), None)  # e.g. HalfCheetah's human return
        if env_ret is not None:
            env_ret = env_ret.reshape(stage.shape).float().cpu()
        for t in range(stage.shape[1]):  # a loop over the (few) time steps, batched over envs
            self._max = torch.maximum(self._max, stage[:, t])
            self._ret = self._ret + rew[:, t]
            d = done[:, t]
            if d.any():
                self._done_max.append(self._max[d].clone())
                self._done_ret.append(self._ret[d].clone())
                if env_ret is not None:
                    self._done_env_ret.append(env_ret[:, t][d])
                self._max = torch.where(d, 0, self._max)
                self._ret = torch.where(d, 0.0, self._ret)

    def pop(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Highest stages and returns of the episodes finished since the last call."""
        m = torch.cat(self._done_max) if self._done_max else torch.zeros(0, dtype=torch.long)
        r = torch.cat(self._done_ret) if self._done_ret else torch.zeros(0)
        self._done_max, self._done_ret = [], []
        return m, r

    def pop_env_returns(self) -> torch.Tensor:
        """The env's own returns (its ``episode_return`` output) of the episodes finished since the last call; empty for envs without one."""
        out = torch.cat(self._done_env_ret) if self._done_env_ret else torch.zeros(0)
        self._done_env_ret = []
        return out


def reach_metrics(prefix: str, highest: torch.Tensor, names: list[str]) -> dict[str, float]:
    """Episode count, per-stage reach rates and success rate of episodes' highest stages.

    Examples:
        >>> reach_metrics("train", torch.tensor([0, 1, 2, 2]), ["grasped", "success"])
        {'train/episodes': 4.0, 'train/reach_grasped': 0.75, 'train/success_rate': 0.5}
        >>> reach_metrics("train", torch.zeros(0), ["success"])
        {}
    """
    if highest.numel() == 0:
        return {}
    out = {f"{prefix}/episodes": float(highest.numel())}
    for k, name in enumerate(names[:-1], start=1):
        out[f"{prefix}/reach_{name}"] = (highest >= k).float().mean().item()
    out[f"{prefix}/success_rate"] = (highest >= len(names)).float().mean().item()
    return out


def evaluate(
    env: EnvBase, policy: Any, episodes: int, horizon: int, names: list[str]
) -> dict[str, float]:
    """Deterministic evaluation: ``episodes`` first episodes over the env's batch.

    Returns ``eval/success_rate``, ``eval/reach_<stage>`` and ``eval/return`` (of the
    reward the agent is trained on) averaged over the episodes; ``eval/env_return``
    for an env that reports its own running return as ``episode_return`` (HalfCheetah:
    the human reward, whatever reward trains the agent); and ``eval/models``: how many
    distinct models (objects, faucets, cabinets) those episodes ran on, for envs that
    report them (:attr:`~torchrl_drs.envs.ManiSkillEnv.model_ids`), so an evaluation
    number says what it rests on. An env with a model set is asked to load new models
    before every round (:meth:`~torchrl_drs.envs.ManiSkillEnv.request_reconfigure`), so
    ``episodes`` episodes on ``n`` envs cover up to ``episodes`` models (a GPU env,
    ``reconfiguration_freq=0``, would keep ``n``; a CPU one, reconfiguring every 4
    episodes, about ``episodes / 4``).

    Examples:
        >>> from torchrl_drs.trainer import make_env
        >>> evaluate(make_env(cfg, 2, seed=0), agent.policy, 4, 100, ["success"])  # doctest: +SKIP
        {'eval/episodes': 4.0, 'eval/success_rate': 0.25, 'eval/return': 0.25}
    """
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        eps = rollout_first_episodes(env, policy, episodes, horizon, keys=_EVAL_KEYS)
    roll, first = eps.rollout, eps.valid
    stage = roll["next", "stage"].reshape(first.shape)
    out = reach_metrics("eval", torch.where(first, stage, 0).amax(-1), names)
    out["eval/return"] = (roll["next", "reward"].reshape(first.shape) * first).sum(-1).mean().item()
    if ("next", "episode_return") in roll.keys(True):  # the env's own running return
        out["eval/env_return"] = eps.at_end(("next", "episode_return")).float().mean().item()
    models = {m for m in eps.model_ids if m is not None}
    if models:
        out["eval/models"] = float(len(models))
    return out


@dataclass
class Evaluation:
    """The periodic deterministic evaluation of a policy: its env, schedule and stage names.

    Examples:
        >>> from torchrl_drs.trainer import make_env
        >>> run_eval = Evaluation(make_env(cfg, 2, 10_000), agent.policy, 10, 100_000, 100, names)  # doctest: +SKIP
        >>> run_eval()["eval/success_rate"]  # doctest: +SKIP
        0.3
    """

    env: EnvBase
    policy: Any
    episodes: int
    every: int  # env steps between evaluations; 0: only the final one
    horizon: int
    names: list[str]

    def __call__(self) -> dict[str, float]:
        """One evaluation (:func:`evaluate`), timed as the ``eval`` phase."""
        with timeit("eval"):
            return evaluate(self.env, self.policy, self.episodes, self.horizon, self.names)


# ----------------------------------------------------------------------- writers
class MetricsCSV:
    """One ``metrics.csv`` per run; on resume, rows after the restored step are dropped.

    Examples:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "metrics.csv"
        >>> log = MetricsCSV(path)
        >>> log.log(10, {"train/return": 1.5})
        >>> log.log(20, {"train/return": 2.0, "eval/success_rate": 0.5})
        >>> path.read_text().splitlines()
        ['step,eval/success_rate,train/return', '10,,1.5', '20,0.5,2']
    """

    def __init__(self, path: Path, resume_step: int | None = None) -> None:
        self.path = path
        self.fields: list[str] = []
        self.rows: list[dict[str, Any]] = []
        if resume_step is not None and path.is_file():
            with path.open() as f:
                reader = csv.DictReader(f)
                self.fields = list(reader.fieldnames or [])
                self.rows = [r for r in reader if int(float(r["step"])) <= resume_step]
        self._write_all()

    def _write_all(self) -> None:
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.fields or ["step"], restval="")
            writer.writeheader()
            writer.writerows(self.rows)
        os.replace(tmp, self.path)

    def log_metrics(self, metrics: Mapping[str, float], step: int) -> None:
        """:meth:`log` with the argument order of torchrl's loggers (``Logger.log_metrics``)."""
        self.log(step, metrics)

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        """Appends a row (rewriting the file when a new column appears)."""
        row = {"step": step, **{k: f"{v:.6g}" for k, v in metrics.items()}}
        new = [k for k in row if k not in self.fields]
        self.rows.append(row)
        if new:
            self.fields = ["step", *sorted({*self.fields, *new} - {"step"})]
            self._write_all()
        else:
            with self.path.open("a", newline="") as f:
                csv.DictWriter(f, fieldnames=self.fields, restval="").writerow(row)


def make_logger(cfg: DictConfig, run_dir: Path) -> Any | None:
    """The torchrl logger ``logger.backend`` names beside metrics.csv (``None`` for ``csv``).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> make_logger(OmegaConf.create({"logger": {"backend": "csv"}}), Path(".")) is None
        True
    """
    backend = cfg.logger.get("backend", "csv")
    if backend == "csv":
        return None
    from torchrl.record.loggers import get_logger

    name = f"{cfg.phase}-{cfg.task.name}-{cfg.reward.name}-seed{cfg.seed}"
    if backend == "wandb":
        mode = cfg.logger.get("mode", "online")
        return get_logger(
            "wandb",
            logger_name=str(run_dir),
            experiment_name=name,
            wandb_kwargs={
                "mode": mode,
                "offline": mode == "offline",
                "project": cfg.logger.get("project", "torchrl-drs"),
                "config": OmegaConf.to_container(cfg, resolve=True),
            },
        )
    if backend == "tensorboard":
        return get_logger("tensorboard", logger_name=str(run_dir), experiment_name=name)
    raise config_error("logger.backend", backend, "'csv', 'wandb' or 'tensorboard'")
