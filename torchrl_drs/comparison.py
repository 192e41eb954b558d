"""The comparison runner behind ``drs-compare``: learn a reward once, compare rewards on a family's test tasks.

``drs-compare`` is a Hydra app over ``conf/compare.yaml`` that always sweeps
(``hydra.mode: MULTIRUN``): one job per (``rewards``, ``seed``): ``rewards`` names one reward per job, the sweep lists several. A job whose reward is
learned (:func:`~torchrl_drs.builders.learns_reward`: ``drs``, ``one_stage``, ...)
first runs the learning phase on the family's training task (``<family>_train``,
with scripted demos), then reuses the frozen reward; a baseline reward (``sparse``,
``stage_offset``, ...) only reuses. Each reuse run trains a fresh agent on every
split of ``variants`` (``test``, optionally ``train``). Because each job is
self-contained, the same sweep runs on any Hydra launcher: ``joblib`` (the default,
local processes), ``submitit_local`` or ``submitit_slurm``. When the sweep ends,
:class:`~torchrl_drs.comparison_report.CompareReport` writes one table and the curves
into the sweep folder (:func:`~torchrl_drs.comparison_report.write_report`).

A job continues what its folder holds (``resume: true``): a finished phase
(``done.json``) is skipped and an interrupted one resumes from its newest intact
checkpoint. A stop signal (:data:`~torchrl_drs.trainer.STOP_SIGNALS`) makes the
trainer checkpoint and stop; under submitit the job then hands the stop to
submitit's own handler, which requeues the job with the same overrides, and the
requeued job resumes from that checkpoint.

Examples:
    >>> phase_overrides("learn", task="point_pick_place_train", reward="drs", seed=1,
    ...     algo="sac_cpu", steps=1000, eval_every=500, eval_episodes=8, log_every=500,
    ...     checkpoints=2)[:4]
    ['task=point_pick_place_train', 'reward=drs', 'algo=sac_cpu', 'seed=1']
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

__all__ = [
    "DONE",
    "JOB_FILE",
    "LEARN_DIR",
    "RunStopped",
    "compose_phase",
    "forward_stop_signal",
    "git_commit",
    "phase_overrides",
    "reuse_dir",
    "run_comparison_job",
    "run_phase",
]

#: Written into a phase's folder when it finished: its final metrics (the job skips it then).
DONE = "done.json"
#: Written into a job's folder: what the job ran (read by the report).
JOB_FILE = "job.json"
#: The learning run's folder inside a job's folder.
LEARN_DIR = "learn"


class RunStopped(RuntimeError):
    """A phase stopped before its budget (a stop signal); its checkpoint is on disk.

    Raised by :func:`run_phase` for the phase that the signal stopped, and by
    :func:`run_comparison_job` for every job of the same process queued after it.

    Examples:
        >>> _STOP["requested"] = True  # what a stop signal leaves behind in a job's process
        >>> run_comparison_job(OmegaConf.create({"rewards": "drs", "seed": 1}))
        Traceback (most recent call last):
        ...
        torchrl_drs.comparison.RunStopped: not started (drs, seed 1): a stop signal stopped this sweep. Run the same drs-compare command with hydra.sweep.dir=<this sweep's folder> to continue it.
        >>> _STOP["requested"] = False
    """


def git_commit(path: str | Path | None = None) -> str:
    """The commit of the repository holding ``path`` (default: this package), ``+dirty`` if modified.

    Examples:
        >>> git_commit("/") in ("unknown",) or len(git_commit("/")) >= 7
        True
    """
    import torchrl_drs

    where = Path(path) if path is not None else Path(torchrl_drs.__file__).resolve().parent

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(where), *args], capture_output=True, text=True, check=True
        ).stdout.strip()

    try:
        sha = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")


def reuse_dir(variant: str) -> str:
    """The folder of a job's reuse run on ``variant``.

    Examples:
        >>> reuse_dir("test")
        'reuse-test'
    """
    return f"reuse-{variant}"


def phase_overrides(
    phase: str,
    *,
    task: str,
    reward: str,
    seed: int,
    algo: str,
    steps: int,
    eval_every: int,
    eval_episodes: int,
    log_every: int,
    checkpoints: int,
    extra: Sequence[str] = (),
) -> list[str]:
    """The ``drs-learn`` / ``drs-reuse`` overrides of one run of a comparison.

    Every run of a comparison shares the agent (``algo``), the evaluation (greedy,
    ``eval_episodes`` episodes side by side every ``eval_every`` env steps) and the
    logging; ``extra`` (the experiment's own overrides) comes last and wins.

    Examples:
        >>> phase_overrides("reuse", task="navigation_test", reward="sparse", seed=0,
        ...     algo="dqn", steps=1000, eval_every=500, eval_episodes=10, log_every=500,
        ...     checkpoints=1, extra=["algo.agent.lr=1e-4"])[-1]
        'algo.agent.lr=1e-4'
    """
    if phase not in ("learn", "reuse"):
        raise ValueError(f"phase must be 'learn' or 'reuse', got {phase!r}.")
    return [
        f"task={task}",
        f"reward={reward}",
        f"algo={algo}",
        f"seed={seed}",
        f"total_steps={steps}",
        f"eval.every={eval_every}",
        f"eval.episodes={eval_episodes}",
        f"eval.num_envs={eval_episodes}",
        f"log_every={log_every}",
        f"checkpoint.every={max(steps // max(checkpoints, 1), 1)}",
        "progress=false",
        *extra,
    ]


def compose_phase(phase: str, overrides: Sequence[str]) -> DictConfig:
    """``conf/<phase>.yaml`` with ``overrides``, inside a Hydra app or outside one.

    Examples:
        >>> compose_phase("reuse", ["task=navigation_test", "reward=sparse"]).task.family
        'navigation'
    """
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from torchrl_drs.config import check_overrides

    check_overrides(overrides)
    if GlobalHydra.instance().is_initialized():  # inside drs-compare: its config search path
        return compose(phase, overrides=list(overrides))
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return compose(phase, overrides=list(overrides))


def _has_checkpoint(run_dir: Path) -> bool:
    ckpt = run_dir / "checkpoints"
    return ckpt.is_dir() and any(ckpt.iterdir())


#: Set once a stop signal ended a run (or reached the sweep's process): this process
#: starts no further job (Hydra's launchers go on to the next job after a failed one).
_STOP = {"requested": False}


def _job_registry(parent: int) -> Path:
    """Where the job processes of the ``drs-compare`` process ``parent`` write their pids."""
    import tempfile

    return Path(tempfile.gettempdir()) / f"drs-compare-{parent}-jobs"


@contextlib.contextmanager
def _registered_job() -> Iterator[None]:
    """Marks this process as running a comparison job for its parent, while it does.

    Only a job in a process of its own (a local launcher's worker) registers: a job
    run inside the ``drs-compare`` process itself gets its signals directly.
    """
    import os

    parent = os.getppid()
    registry = _job_registry(parent)
    if not registry.is_dir():  # the sweep's process did not install forward_stop_signal
        yield
        return
    mark = registry / str(os.getpid())
    mark.touch()
    try:
        yield
    finally:
        mark.unlink(missing_ok=True)


def forward_stop_signal() -> None:
    """Makes a SIGTERM to the sweep's own process reach the jobs running beside it.

    With joblib's local launcher (loky workers) the jobs run in child processes that a
    ``kill <pid>`` of ``drs-compare`` does not reach: the parent died and the orphaned
    workers went on to start the queued jobs. With this handler the parent passes the
    signal on to the workers that are running a job (each registers its pid while it
    does; an idle worker is left alone, since loky answers a dead worker by killing
    the whole pool, including jobs still writing their checkpoint) and waits: each
    running job's trainer checkpoints and stops, the job raises :class:`RunStopped`,
    and no queued job starts. Rerunning the command with the same ``hydra.sweep.dir``
    continues the sweep. A second SIGTERM, or one when no job runs in a process of
    its own (joblib with ``n_jobs=1`` runs them in this process, whose trainer catches
    the signal itself; submitit's launchers have their own processes), has the default
    effect: the process ends.

    Examples:
        >>> import signal
        >>> previous = signal.getsignal(signal.SIGTERM)
        >>> forward_stop_signal()
        >>> signal.getsignal(signal.SIGTERM).__name__
        'forward'
        >>> _ = signal.signal(signal.SIGTERM, previous)
    """
    import atexit
    import os
    import shutil

    _STOP["requested"] = False
    registry = _job_registry(os.getpid())
    registry.mkdir(exist_ok=True)
    atexit.register(shutil.rmtree, registry, ignore_errors=True)

    def forward(signum: int, _frame: Any) -> None:
        signal.signal(signum, signal.SIG_DFL)  # a second one ends this process
        pids = [int(p.name) for p in registry.iterdir() if p.name.isdigit()]
        if not pids:
            os.kill(os.getpid(), signum)  # nothing to pass on: the default effect
            return
        _STOP["requested"] = True
        print(
            f"[drs-compare] {signal.Signals(signum).name}: passed on to the {len(pids)} "
            "running jobs; they checkpoint and stop, the queued ones do not start",
            flush=True,
        )
        for pid in pids:
            try:
                os.kill(pid, signum)
            except ProcessLookupError:
                pass

    signal.signal(signal.SIGTERM, forward)


def _hand_stop_to_submitit() -> None:
    """Under submitit, calls its timeout / preemption handler: it requeues the job and exits."""
    try:
        import submitit
    except ImportError:
        return
    env = submitit.JobEnvironment
    try:
        active = env().activated()
    except RuntimeError:  # not inside a submitit job
        return
    if not active:
        return
    sig = env._usr_sig()
    handler = signal.getsignal(sig)
    if callable(handler):
        # submitit's SignalHandler.checkpoint_and_try_requeue: pickles the job's
        # `checkpoint()` (hydra-submitit: the same overrides), requeues, exits
        handler(sig, None)


def run_phase(
    phase: str, overrides: Sequence[str], run_dir: str | Path, *, resume: bool = True
) -> dict[str, float]:
    """Runs one learning or reuse run into ``run_dir``, continuing what the folder holds.

    A folder with ``done.json`` is finished: its metrics come back without a run. A
    folder with checkpoints resumes from the newest intact one (``resume=true``), or
    is refused with ``resume=False``. A run that a stop signal ended before its
    budget is handed to submitit's requeue when it runs under submitit, else
    :class:`RunStopped` is raised (the checkpoint is on disk: run it again).

    Returns:
        the run's final metrics (:func:`torchrl_drs.trainer.train`).

    Examples:
        >>> overrides = phase_overrides("reuse", task="navigation_test", reward="sparse", seed=0,
        ...     algo="dqn", steps=2000, eval_every=1000, eval_episodes=10, log_every=1000,
        ...     checkpoints=1)
        >>> run_phase("reuse", overrides, "outputs/job/reuse-test")  # doctest: +SKIP
        >>> import tempfile
        >>> run_dir = Path(tempfile.mkdtemp()) / "reuse-test"
        >>> run_dir.mkdir()
        >>> _ = (run_dir / DONE).write_text(json.dumps({"step": 2000.0, "eval/success_rate": 0.75}))
        >>> run_phase("reuse", overrides, run_dir)  # finished earlier: not run again
        [drs-compare] .../reuse-test finished earlier: skipped
        {'step': 2000.0, 'eval/success_rate': 0.75}
        >>> (run_dir / DONE).unlink()
        >>> (run_dir / "checkpoints" / "checkpoint-000000001000").mkdir(parents=True)
        >>> run_phase("reuse", overrides, run_dir, resume=False)
        Traceback (most recent call last):
        ...
        torchrl_drs.config.ConfigError: config key 'resume': expected true, or an empty run folder, got False. .../reuse-test holds checkpoints of an earlier run. ...
    """
    from torchrl_drs.config import config_error
    from torchrl_drs.trainer import train

    run_dir = Path(run_dir)
    done = run_dir / DONE
    if done.is_file():
        print(f"[drs-compare] {run_dir} finished earlier: skipped")
        return json.loads(done.read_text())
    again = _has_checkpoint(run_dir)
    if again and not resume:
        raise config_error(
            "resume",
            False,
            "true, or an empty run folder",
            f"{run_dir} holds checkpoints of an earlier run. Pass resume=true to continue "
            "it, or give the sweep a new hydra.sweep.dir.",
        )
    cfg = compose_phase(phase, [*overrides, f"resume={str(again).lower()}"])
    run_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    final = train(cfg, run_dir)
    if final["step"] < cfg.total_steps:
        _hand_stop_to_submitit()
        _STOP["requested"] = True  # the queued jobs of this process must not start
        raise RunStopped(
            f"{run_dir}: stopped by a signal at step {final['step']:.0f} of {cfg.total_steps} "
            "(checkpointed). Run the same drs-compare command with "
            "hydra.sweep.dir=<this sweep's folder> to continue it."
        )
    final["wall_s"] = time.perf_counter() - t0
    # the code this phase ran at (a later invocation that skips it must not restamp it)
    done.write_text(json.dumps({**final, "commit": git_commit()}, indent=1))
    return final


def _demos(cfg: DictConfig, job_dir: Path, one_stage: bool = False) -> str | None:
    """The learning phase's demos: ``demos.path``, or ``demos.count`` scripted ones written into the job.

    A one-stage reward (``reward.one_stage``) trains on observations without the stage
    indicators; ManiSkill demos (``.h5``) are read in that layout by the trainer, a
    ``.pt`` file of the family's own writer gets a one-stage copy: the same rows
    without the indicator features, which the trainer appends last
    (:class:`~torchrl_drs.stages.StageIndicatorTransform`), and with stage 1 only
    where the episode succeeded.
    """
    from torchrl_drs.envs.family import get_family

    family = get_family(cfg.family)
    if cfg.demos.get("path"):
        path = Path(str(cfg.demos.path))
    elif cfg.demos.get("count"):
        path = job_dir / f"demos_{cfg.family}_train{'.pt' if family.demo_writer else '.h5'}"
        if not path.is_file():
            family.make_demos(int(cfg.demos.count), path, split="train", seed=0, verbose=False)
    else:
        return None
    n_indicators = len(family.indicators)
    if not one_stage or path.suffix != ".pt" or n_indicators == 0:
        return str(path)
    import torch
    from tensordict import TensorDict

    out = job_dir / f"{path.stem}_one_stage.pt"
    if not out.is_file():
        demos = TensorDict(torch.load(path, weights_only=True))
        for key in ("observation", ("next", "observation")):
            demos.set(key, demos.get(key)[..., :-n_indicators].clone())
        for key in ("stage", ("next", "stage")):  # one stage: 1 once successful
            if key in demos.keys(include_nested=True):
                demos.set(key, (demos.get(key) > n_indicators).long())
        torch.save(demos.to_dict(), out)
    return str(out)


def _task(cfg: DictConfig, variant: str) -> str:
    from torchrl_drs.config import config_error

    tasks = cfg.get("tasks") or {}
    if variant not in tasks:
        raise config_error(
            "variants",
            variant,
            f"one of {list(tasks)} (the keys of `tasks`)",
            f"Add `tasks.{variant}=<a conf/task name>` or drop it from `variants`.",
        )
    return str(tasks[variant])


def run_comparison_job(cfg: DictConfig, job_dir: str | Path | None = None) -> dict[str, float]:
    """One job of a comparison sweep: (learn, then) reuse ``cfg.rewards`` (one name) with ``cfg.seed``.

    The Hydra task function of ``drs-compare``: ``job_dir`` defaults to the job's
    Hydra output folder. Writes ``job.json`` (what ran, read by the report),
    ``learn/`` for a learned reward and ``reuse-<variant>/`` per variant.

    Returns:
        ``{"<variant>/success_rate": final greedy success, ...}``.

    Examples:
        >>> import tempfile
        >>> cfg = compose_phase("compare", ["experiment=navigation", "rewards=sparse", "seed=0"])
        >>> run_comparison_job(cfg, "outputs/compare/navigation/sparse-seed0")  # doctest: +SKIP
        >>> job = Path(tempfile.mkdtemp()) / "sparse-seed0"  # a job whose reuse run finished
        >>> (job / reuse_dir("test")).mkdir(parents=True)
        >>> _ = (job / reuse_dir("test") / DONE).write_text(json.dumps({"eval/success_rate": 0.9}))
        >>> run_comparison_job(cfg, job)
        [drs-compare] .../sparse-seed0/reuse-test finished earlier: skipped
        [drs-compare] sparse-seed0: test/success_rate 0.90
        {'test/success_rate': 0.9}
        >>> record = json.loads((job / JOB_FILE).read_text())  # what the report reads
        >>> record["reward"], record["learned"], record["tasks"]["test"]
        ('sparse', False, 'navigation_test')
    """
    if _STOP["requested"]:
        raise RunStopped(
            f"not started ({cfg.rewards}, seed {cfg.seed}): a stop signal stopped this "
            "sweep. Run the same drs-compare command with hydra.sweep.dir=<this sweep's "
            "folder> to continue it."
        )
    with _registered_job():  # forward_stop_signal passes a SIGTERM on to this process
        return _run_job(cfg, job_dir)


def _run_job(cfg: DictConfig, job_dir: str | Path | None) -> dict[str, float]:
    from torchrl_drs.builders import learns_reward

    if job_dir is None:
        from hydra.core.hydra_config import HydraConfig

        job_dir = HydraConfig.get().runtime.output_dir
        job_num = int(HydraConfig.get().job.get("num") or 0)
    else:
        job_num = 0
    job_dir = Path(job_dir)
    job_dir.mkdir(parents=True, exist_ok=True)
    variants = [str(v) for v in cfg.variants]
    common = dict(
        reward=str(cfg.rewards),
        seed=int(cfg.seed),
        algo=str(cfg.agent),
        eval_every=int(cfg.eval.every),
        eval_episodes=int(cfg.eval.episodes),
        log_every=int(cfg.log_every),
        checkpoints=int(cfg.checkpoints),
    )
    shared = [str(o) for o in cfg.overrides]
    learn_overrides = phase_overrides(
        "learn",
        task=_task(cfg, "train"),
        steps=int(cfg.learn.steps),
        extra=[*shared, *map(str, cfg.learn.overrides)],
        **common,
    )
    # only a learned reward runs the learning phase (its overrides may name reward.disc)
    base = compose_phase("learn", [f"task={_task(cfg, 'train')}", f"reward={cfg.rewards}"])
    learned = learns_reward(base)
    record: dict[str, Any] = {
        "family": str(cfg.family),
        "reward": str(cfg.rewards),
        "seed": int(cfg.seed),
        "job_num": job_num,
        "learned": learned,
        "variants": variants,
        "tasks": {v: _task(cfg, v) for v in {"train", *variants}},
        "config": OmegaConf.to_container(cfg, resolve=True),
        "demos": None,
        # this invocation's commit; each phase records its own in its done.json, which
        # is what the report says the job was measured at
        "commit": git_commit(),
    }
    out: dict[str, float] = {}
    reward_override: list[str] = []
    if learned:
        record["demos"] = _demos(cfg, job_dir, one_stage=bool(base.reward.get("one_stage")))
        demos = [f"demos={record['demos']}"] if record["demos"] else []
        final = run_phase(
            "learn", [*learn_overrides, *demos], job_dir / LEARN_DIR, resume=cfg.resume
        )
        out["learn/success_rate"] = float(final.get("eval/success_rate", float("nan")))
        reward_override = [f"reward.checkpoint={(job_dir / LEARN_DIR / 'reward.pt').resolve()}"]
    (job_dir / JOB_FILE).write_text(json.dumps(record, indent=1))
    for variant in variants:
        overrides = phase_overrides(
            "reuse",
            task=_task(cfg, variant),
            steps=int(cfg.reuse.steps),
            extra=[*reward_override, *shared, *map(str, cfg.reuse.overrides)],
            **common,
        )
        final = run_phase("reuse", overrides, job_dir / reuse_dir(variant), resume=cfg.resume)
        out[f"{variant}/success_rate"] = float(final.get("eval/success_rate", float("nan")))
    print(f"[drs-compare] {job_dir.name}: " + ", ".join(f"{k} {v:.2f}" for k, v in out.items()))
    return out
