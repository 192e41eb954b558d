"""The one training loop of both DrS phases (reward learning and reward reuse).

``train(cfg)`` reads a composed Hydra config (see ``conf/``) and runs, top to
bottom:

    torchrl Collector -> SAC replay buffer (+ StageBuffers when learning a reward)
    -> SAC updates (torchrl SACLoss + SoftUpdate) at the configured
       update-to-data ratio, the reward recomputed at sample time by
       StageRewardTransform
    -> one discriminator step per SAC update for the heads still training,
       head early stop judged every logging window
    -> periodic deterministic evaluation (success, per-stage reach, return)
    -> metrics.csv (+ wandb / tensorboard) -> rotated checkpoints

The learning phase (``phase=learn``) trains the discriminator and writes
``reward.pt``; the reuse phase (``phase=reuse``) loads a reward artifact,
checks it against the env, freezes it and trains a fresh agent. Everything else
is the same code.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import signal
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.checkpoint import Checkpoint, GlobalRNGState, RunCheckpointer, resolve_checkpoint_path
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_drs.agents import make_agent
from torchrl_drs.buffers import StageBuffers
from torchrl_drs.checkpoint import check_compatible, load_reward, save_reward
from torchrl_drs.early_stop import HeadEarlyStop
from torchrl_drs.envs.family import get_family
from torchrl_drs.modules import StageDiscriminator
from torchrl_drs.objectives import DiscriminatorLoss
from torchrl_drs.reward import FORMULATIONS, StageRewardTransform
from torchrl_drs.stages import StageIndicatorTransform

__all__ = [
    "ConfigError",
    "EpisodeTracker",
    "NonFiniteError",
    "evaluate",
    "make_env",
    "train",
    "validate_config",
]

#: Rewards that come from a learned discriminator (trained when phase=learn,
#: loaded from ``reward.checkpoint`` when phase=reuse).
LEARNED = ("drs", "sum_tanh")


class ConfigError(ValueError):
    """A config value is wrong; the message names the key, the value and the fix."""


class NonFiniteError(FloatingPointError):
    """NaN or inf in observations or losses; the run stopped after a checkpoint."""


# --------------------------------------------------------------------------- config
def _bad(key: str, value: Any, expected: str, fix: str = "") -> ConfigError:
    return ConfigError(f"config key {key!r}: expected {expected}, got {value!r}. {fix}".strip())


def validate_config(cfg: DictConfig) -> None:
    """Fails before any training on a config that cannot work, naming the key.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"phase": "learn", "total_steps": -1})
        >>> validate_config(cfg)
        Traceback (most recent call last):
        ...
        torchrl_drs.trainer.ConfigError: config key 'total_steps': expected a positive integer, got -1.
    """
    if cfg.get("phase") not in ("learn", "reuse"):
        raise _bad("phase", cfg.get("phase"), "'learn' or 'reuse'")
    for key in ("total_steps",):
        v = cfg.get(key)
        if not isinstance(v, int) or v <= 0:
            raise _bad(key, v, "a positive integer")
    for key in ("task", "algo", "reward", "eval", "checkpoint"):
        if cfg.get(key) is None:
            raise _bad(
                key, None, "a config group", f"Pick one, e.g. `{key}=...` (see conf/{key}/)."
            )
    algo, reward = cfg.algo, cfg.reward
    for key in ("num_envs", "batch_size", "train_every", "hidden", "depth"):
        v = algo.get(key)
        if not isinstance(v, int) or v <= 0:
            raise _bad(f"algo.{key}", v, "a positive integer")
    if algo.train_every % algo.num_envs:
        raise _bad(
            "algo.train_every",
            algo.train_every,
            f"a multiple of algo.num_envs={algo.num_envs}",
            "Each training round collects the same number of steps from every env.",
        )
    for key in ("utd", "gamma", "tau", "lr"):
        v = algo.get(key)
        if not isinstance(v, (int, float)) or v <= 0:
            raise _bad(f"algo.{key}", v, "a positive number")
    if not isinstance(algo.get("learning_starts"), int) or algo.learning_starts < 0:
        raise _bad("algo.learning_starts", algo.get("learning_starts"), "an integer >= 0")
    formulation = reward.get("formulation")
    if formulation is not None and formulation not in FORMULATIONS:
        raise _bad(
            "reward.formulation",
            formulation,
            f"one of {list(FORMULATIONS)} or null (the env's reward)",
        )
    if reward.get("env_reward_mode") not in ("sparse", "dense", "normalized_dense"):
        raise _bad(
            "reward.env_reward_mode",
            reward.get("env_reward_mode"),
            "'sparse', 'dense' or 'normalized_dense'",
        )
    if cfg.phase == "reuse" and formulation in LEARNED and not reward.get("checkpoint"):
        raise _bad(
            "reward.checkpoint",
            reward.get("checkpoint"),
            "the path of a reward.pt written by drs-learn",
            "Run drs-learn first, then `drs-reuse reward.checkpoint=/path/to/reward.pt`.",
        )
    if cfg.phase == "reuse" and reward.get("checkpoint") and not Path(reward.checkpoint).is_file():
        raise _bad("reward.checkpoint", reward.checkpoint, "an existing file")
    if cfg.get("demos") and not Path(cfg.demos).is_file():
        raise _bad(
            "demos",
            cfg.demos,
            "an existing demo file (.pkl of the reference format, ManiSkill .h5 "
            "trajectory, or .pt TensorDict)",
        )
    _check_family(cfg)
    for key in ("every", "episodes"):
        v = cfg.eval.get(key)
        if not isinstance(v, int) or v < 0:
            raise _bad(f"eval.{key}", v, "an integer >= 0 (0 disables evaluation)")
    v = cfg.checkpoint.get("every")
    if not isinstance(v, int) or v <= 0:
        raise _bad("checkpoint.every", v, "a positive integer (env steps between checkpoints)")
    target = str(cfg.task.env.get("_target_", ""))
    if not target.startswith("torchrl_drs."):
        raise _bad(
            "task.env._target_",
            target,
            "a torchrl_drs class (e.g. torchrl_drs.envs.ManiSkillEnv)",
            "Only the project's own classes are instantiated from configs.",
        )


def _check_family(cfg: DictConfig) -> None:
    """The task config agrees with its declared family (stages, success key, model set)."""
    name = cfg.task.get("family")
    if name is None:
        return  # a task of the user's own, described by the config alone
    try:
        family = get_family(name)
    except KeyError as err:
        raise _bad("task.family", name, "a registered task family", str(err.args[0])) from None
    for key, want in (
        ("indicators", dict(family.indicators)),
        ("success_key", family.success_key),
    ):
        got = cfg.task.get(key)
        got = dict(got) if isinstance(got, Mapping) else got
        if got is not None and got != want:
            raise _bad(
                f"task.{key}",
                got,
                f"{want!r} (task family {name!r})",
                "The stage design belongs to the family: change it in the family's module, "
                f"or drop task.{key} to use the family's.",
            )
    option = family.asset_option
    objects = cfg.task.env.get("objects")
    if objects is not None and option != "objects":
        raise _bad(
            "objects",
            objects,
            "no object set: this task has a fixed scene",
            f"objects= applies to task families with an object set; drop it for task={cfg.task.name}.",
        )
    if option is not None and cfg.task.env.get(option) is not None:
        value = cfg.task.env.get(option)
        if value not in family.asset_choices:
            raise _bad(
                f"task.env.{option}",
                value,
                f"one of {list(family.asset_choices)} (task family {name!r})",
            )


# ----------------------------------------------------------------------------- env
def _indicators(cfg: DictConfig) -> dict[str, Any]:
    if cfg.reward.get("one_stage", False):
        return {}
    return dict(cfg.task.get("indicators") or {})


def make_env(cfg: DictConfig, num_envs: int, seed: int) -> TransformedEnv:
    """The task's env with its stage indicators appended (and the env reward mode of the reward).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"task": {"env": {"_target_": "torchrl_drs.envs.ManiSkillEnv",
        ...     "env_id": "PickCube-v1"}, "indicators": {"grasped": "is_grasped"}},
        ...     "reward": {"env_reward_mode": "sparse"}})
        >>> env = make_env(cfg, num_envs=1, seed=0)  # doctest: +SKIP
    """
    from hydra.utils import instantiate

    kwargs: dict[str, Any] = {
        "num_envs": num_envs,
        "seed": seed,
        "reward_mode": cfg.reward.env_reward_mode,
    }
    if cfg.get("device"):
        kwargs["device"] = cfg.device
    base = instantiate(cfg.task.env, **kwargs)
    stages = StageIndicatorTransform(
        _indicators(cfg), success_key=cfg.task.get("success_key", "success")
    )
    return TransformedEnv(base, stages)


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

    def update(self, batch: TensorDictBase) -> None:
        stage = batch["next", "stage"].squeeze(-1).long().cpu()
        done = batch["next", "done"].squeeze(-1).cpu()
        rew = batch["next", "reward"].squeeze(-1).float().cpu()
        for t in range(stage.shape[1]):  # a loop over the (few) time steps, batched over envs
            self._max = torch.maximum(self._max, stage[:, t])
            self._ret = self._ret + rew[:, t]
            d = done[:, t]
            if d.any():
                self._done_max.append(self._max[d].clone())
                self._done_ret.append(self._ret[d].clone())
                self._max = torch.where(d, 0, self._max)
                self._ret = torch.where(d, 0.0, self._ret)

    def pop(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Highest stages and returns of the episodes finished since the last call."""
        m = torch.cat(self._done_max) if self._done_max else torch.zeros(0, dtype=torch.long)
        r = torch.cat(self._done_ret) if self._done_ret else torch.zeros(0)
        self._done_max, self._done_ret = [], []
        return m, r


def _reach_metrics(prefix: str, highest: torch.Tensor, names: list[str]) -> dict[str, float]:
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

    Returns ``eval/success_rate``, ``eval/reach_<stage>`` and ``eval/return`` (the
    env's own reward) averaged over the episodes.
    """
    n_envs = env.batch_size[0] if env.batch_size else 1
    highest, returns = [], []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(math.ceil(episodes / n_envs)):
            roll = env.rollout(horizon, policy, break_when_any_done=False, auto_reset=True)
            done = roll["next", "done"].squeeze(-1)
            # steps of each env's first episode: no done strictly before
            first = (done.long().cumsum(-1) - done.long()) == 0
            stage = roll["next", "stage"].squeeze(-1)
            highest.append(torch.where(first, stage, 0).amax(-1).cpu())
            returns.append((roll["next", "reward"].squeeze(-1) * first).sum(-1).cpu())
    h = torch.cat(highest)[:episodes]
    out = _reach_metrics("eval", h, names)
    out["eval/return"] = torch.cat(returns)[:episodes].mean().item()
    return out


def discriminator_step(
    loss: DiscriminatorLoss,
    optimizer: torch.optim.Optimizer,
    buffers: StageBuffers,
    batch_size: int,
) -> TensorDictBase | None:
    """One discriminator step for every head still training (DRS_SPEC §3); ``None`` if there is none.

    Raises :class:`FloatingPointError` before stepping when the loss is not finite.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> disc = StageDiscriminator(2, 1)
        >>> buffers = StageBuffers(1)
        >>> _ = buffers.add_demos(TensorDict(next=TensorDict(observation=torch.ones(4, 2)), batch_size=[4]))
        >>> discriminator_step(DiscriminatorLoss(disc), torch.optim.Adam(disc.parameters()), buffers, 8) is None
        True
    """
    disc = loss.discriminator
    if bool(disc.done.all()) or not bool(buffers.has_data().any()):
        return None
    out = loss(buffers.sample(batch_size))
    if not torch.isfinite(out["loss_discriminator"]):
        raise FloatingPointError("non-finite loss_discriminator")
    optimizer.zero_grad(set_to_none=True)
    out["loss_discriminator"].backward()
    optimizer.step()
    disc.mark_trained(out["active_heads"])  # only heads that took this step
    return out


# ----------------------------------------------------------------------- logging
class MetricsCSV:
    """One ``metrics.csv`` per run; on resume, rows after the restored step are dropped."""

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

    def log(self, step: int, metrics: Mapping[str, float]) -> None:
        row = {"step": step, **{k: f"{v:.6g}" for k, v in metrics.items()}}
        new = [k for k in row if k not in self.fields]
        self.rows.append(row)
        if new:
            self.fields = ["step", *sorted({*self.fields, *new} - {"step"})]
            self._write_all()
        else:
            with self.path.open("a", newline="") as f:
                csv.DictWriter(f, fieldnames=self.fields, restval="").writerow(row)


def _make_extra_logger(cfg: DictConfig, run_dir: Path):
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
    raise _bad("logger.backend", backend, "'csv', 'wandb' or 'tensorboard'")


class _RunState:
    """Step counters and the schedule, checkpointed with the run."""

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


def _load_demos(path: str, obs_dim: int, cfg: DictConfig) -> TensorDictBase:
    from torchrl_drs.demos import load_maniskill_demos, load_reference_demos

    if path.endswith(".pkl"):
        demos = load_reference_demos(path)
    elif path.endswith(".h5"):
        demos = load_maniskill_demos(
            path, _indicators(cfg), success_key=cfg.task.get("success_key", "success")
        )
    else:
        from tensordict import TensorDict

        demos = (
            TensorDict.load(path)
            if Path(path).is_dir()
            else TensorDict(torch.load(path, weights_only=True))
        )
    got = demos["next", "observation"].shape[-1]
    if got != obs_dim:
        raise _bad(
            "demos",
            path,
            f"observations with {obs_dim} features (this env's layout)",
            f"The file has {got}.",
        )
    return demos


# ------------------------------------------------------------------------- train
def train(cfg: DictConfig, run_dir: str | os.PathLike | None = None) -> dict[str, float]:
    """Runs one phase as configured; returns the final metrics.

    Args:
        cfg: the composed config (``conf/learn.yaml`` or ``conf/reuse.yaml`` + overrides).
        run_dir: where the run writes; defaults to Hydra's run directory (or the cwd).
    """
    validate_config(cfg)
    logging.getLogger("torchrl").setLevel(
        logging.WARNING
    )  # per-storage / per-checkpoint INFO lines
    threads = int(cfg.get("threads", 1))
    # torch is already loaded here (the package imports it), so OMP_NUM_THREADS would be
    # read too late; set_num_threads sets torch's intra-op (OpenMP) pool directly.
    torch.set_num_threads(threads)
    if run_dir is None:
        try:
            from hydra.core.hydra_config import HydraConfig

            run_dir = HydraConfig.get().runtime.output_dir
        except ValueError:
            run_dir = os.getcwd()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt_dir = run_dir / "checkpoints"
    resume_path = None
    if cfg.get("resume"):
        if ckpt_dir.is_dir() and any(p.name.startswith("checkpoint-") for p in ckpt_dir.iterdir()):
            resume_path = ckpt_dir
        else:
            print(
                f"[drs] resume=true but {ckpt_dir} has no checkpoint: starting from scratch",
                file=sys.stderr,
            )
    OmegaConf.save(cfg, run_dir / "config.yaml", resolve=True)

    algo, rcfg = cfg.algo, cfg.reward
    device = torch.device(cfg.get("device") or "cpu")
    torch.manual_seed(cfg.seed)
    learn_reward = cfg.phase == "learn" and rcfg.formulation in LEARNED
    names = [*_indicators(cfg), "success"]
    n_stages = len(names)

    env = make_env(cfg, algo.num_envs, seed=cfg.seed)
    obs_dim = env.observation_spec["observation"].shape[-1]
    horizon = int(cfg.task.get("horizon") or 100)

    # ---- reward
    disc: StageDiscriminator | None = None
    if rcfg.formulation is not None:
        if cfg.phase == "reuse" and rcfg.formulation in LEARNED:
            disc, meta = load_reward(rcfg.checkpoint, map_location=device)
            check_compatible(meta, env)
            disc.mark_all_trained()
            disc.requires_grad_(False)
            print(
                f"[drs] reusing reward {rcfg.checkpoint} (task family {meta.get('task_family')!r}, K={meta['n_stages']}), frozen"
            )
        else:
            hidden = (rcfg.get("disc") or {}).get("hidden", 32)  # unused by fixed formulations
            disc = StageDiscriminator(obs_dim, n_stages, hidden=hidden).to(device)
    algo_kwargs = OmegaConf.to_container(algo, resolve=True)
    if algo.get("eps_fraction") is not None and algo.get("eps_steps") is None:
        algo_kwargs["eps_steps"] = max(1, int(algo.eps_fraction * cfg.total_steps))
    agent = make_agent(algo_kwargs, obs_dim, env.action_spec_unbatched, device=device)
    buffer_size = int(algo.get("buffer_size") or cfg.total_steps)
    if resume_path is not None:
        # The replay storage is restored as saved: keep its capacity even when the resumed
        # run extends total_steps (beyond it the buffer overwrites its oldest rows).
        saved = Checkpoint.read_component(resolve_checkpoint_path(resume_path), "config")
        saved_size = int(saved["algo"].get("buffer_size") or saved["total_steps"])
        if saved_size != buffer_size:
            print(
                f"[drs] resume: keeping the saved replay capacity {saved_size} (config asks {buffer_size})"
            )
            buffer_size = saved_size
    rb = ReplayBuffer(
        storage=LazyTensorStorage(buffer_size, device=device), batch_size=algo.batch_size
    )
    if disc is not None:
        rb.append_transform(StageRewardTransform(disc, formulation=rcfg.formulation))

    stage_buffers = disc_loss = disc_optim = early_stop = None
    if learn_reward:
        stage_buffers = StageBuffers(n_stages, capacity=rcfg.disc.get("capacity"), device=device)
        disc_loss = DiscriminatorLoss(disc)
        disc_optim = torch.optim.Adam(disc.parameters(), lr=rcfg.disc.lr, fused=True)
        early_stop = HeadEarlyStop(
            n_stages, threshold=rcfg.disc.threshold, min_episodes=rcfg.disc.min_episodes
        )

    state = _RunState()
    components: dict[str, Any] = {
        **agent.checkpoint_components(),
        "replay_buffer": rb,
        "run_state": state,
        "rng": GlobalRNGState(),
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    if disc is not None and learn_reward:
        components.update(
            discriminator=disc,
            disc_optimizer=disc_optim,
            stage_buffers=stage_buffers,
            early_stop=early_stop,
        )
    checkpointer = RunCheckpointer(
        Checkpoint(**components),
        directory=ckpt_dir,
        interval=cfg.checkpoint.every,
        keep_last=cfg.checkpoint.get("keep_last", 2),
        resume_path=resume_path,
        optional=("logger",),
    )
    if checkpointer.restore(map_location=device):
        state.resumes += 1
        if stage_buffers is not None:
            stage_buffers.drop_pending()  # the envs restart: episodes in flight are lost
        print(f"[drs] resumed from {checkpointer.resume_path} at env step {state.step}")
        env.set_seed(cfg.seed + 7919 * state.resumes)
    elif learn_reward and cfg.get("demos"):
        n = stage_buffers.add_demos(_load_demos(str(cfg.demos), obs_dim, cfg))
        print(f"[drs] {n} demo states -> stage buffer B_{n_stages}")
    metrics_csv = MetricsCSV(
        run_dir / "metrics.csv", resume_step=state.step if resume_path else None
    )
    extra_logger = _make_extra_logger(cfg, run_dir)

    eval_env = (
        make_env(cfg, int(cfg.eval.get("num_envs", 1)), seed=cfg.seed + 10_000)
        if cfg.eval.episodes
        else None
    )
    remaining = cfg.total_steps - state.step
    if remaining <= 0:
        print(f"[drs] nothing to do: the run already reached total_steps={cfg.total_steps}")
    n_updates = max(1, int(round(algo.train_every * algo.utd)))
    collector = Collector(
        env,
        agent.policy,
        frames_per_batch=algo.train_every,
        total_frames=max(remaining, algo.train_every),
        init_random_frames=max(0, algo.learning_starts - state.step),
        auto_register_policy_transforms=False,
    )
    tracker = EpisodeTracker(algo.num_envs)
    window: dict[str, list[float]] = {}
    last: dict[str, float] = {}
    t_start, steps_at_start = time.perf_counter(), state.step
    t_window, steps_at_window = t_start, state.step

    def save_now(reason: str) -> None:
        path = checkpointer.save(state.step, force=True)
        print(f"[drs] checkpoint at step {state.step} ({reason}): {path}", file=sys.stderr)

    def stop_on_nonfinite(what: str, value: torch.Tensor) -> None:
        if not torch.isfinite(value).all():
            save_now("last good state before non-finite values")
            raise NonFiniteError(
                f"{what} contains NaN or inf at env step {state.step}; the last good state is checkpointed "
                f"in {ckpt_dir}. Check the env's observations and the learning rates."
            )

    from tqdm import tqdm

    bar = tqdm(
        total=cfg.total_steps,
        initial=state.step,
        unit="step",
        dynamic_ncols=True,
        mininterval=2.0,
        disable=not cfg.get("progress", True),
    )
    # SIGTERM (e.g. SLURM preemption): checkpoint, then stop. SIGKILL loses at most one interval.
    stop = {"flag": False}
    prev_handler = signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__("flag", True))
    try:
        for batch in collector if remaining > 0 else ():
            stop_on_nonfinite("observation ('next', 'observation')", batch["next", "observation"])
            state.step += batch.numel()
            agent.set_env_steps(state.step)
            rb.extend(batch.reshape(-1))
            tracker.update(
                batch
            )  # the env's own reward (the learned one is applied at sample time)
            if stage_buffers is not None:
                early_stop.update(stage_buffers.extend(batch))
            if state.step >= algo.learning_starts:
                for _ in range(n_updates):
                    sample = rb.sample()
                    try:
                        out = agent.update(sample)  # checks its losses before any step
                    except FloatingPointError as err:
                        save_now("last good state before non-finite losses")
                        raise NonFiniteError(
                            f"{err} at env step {state.step} (update {state.updates}); the last good "
                            f"state is checkpointed in {ckpt_dir}. Lower the learning rates or check the rewards."
                        ) from err
                    state.updates += 1
                    window.setdefault("train/sampled_reward", []).append(
                        float(sample["next", "reward"].mean())
                    )
                    if disc_loss is not None:
                        try:
                            d = discriminator_step(
                                disc_loss, disc_optim, stage_buffers, rcfg.disc.batch_size
                            )
                        except FloatingPointError as err:
                            save_now("last good state before a non-finite discriminator loss")
                            raise NonFiniteError(
                                f"{err} at env step {state.step}; the last good state is checkpointed in {ckpt_dir}."
                            ) from err
                        for k in range(n_stages) if d is not None else ():
                            if bool(d["active_heads"][k]):
                                window.setdefault(f"disc/accuracy_head{k}", []).append(
                                    float(d["accuracy_per_head"][k])
                                )
                for key in ("loss", "loss_actor", "loss_qvalue", "alpha", "entropy", "epsilon"):
                    if key in out.keys():
                        window.setdefault(f"train/{key}", []).append(float(out[key]))
            collector.update_policy_weights_()
            bar.update(batch.numel())

            if state.step >= state.next_log:
                highest, returns = tracker.pop()
                metrics = {k: sum(v) / len(v) for k, v in window.items()}
                window.clear()
                metrics.update(_reach_metrics("train", highest, names))
                if returns.numel():
                    metrics["train/return"] = returns.mean().item()
                now = time.perf_counter()
                # since this process started (resumes restart it), and over this window alone
                metrics["time/env_steps_per_s"] = (state.step - steps_at_start) / max(
                    now - t_start, 1e-9
                )
                metrics["time/window_env_steps_per_s"] = (state.step - steps_at_window) / max(
                    now - t_window, 1e-9
                )
                t_window, steps_at_window = now, state.step
                if early_stop is not None:
                    early_stop.end_window()
                    early_stop.apply(disc)
                    metrics.update(
                        {f"disc/head{k}_done": float(disc.done[k]) for k in range(n_stages)}
                    )
                    metrics.update(
                        {f"disc/buffer{j}": float(s) for j, s in enumerate(stage_buffers.sizes)}
                    )
                if cfg.eval.episodes and cfg.eval.every and state.step >= state.next_eval:
                    metrics.update(
                        evaluate(eval_env, agent.policy, cfg.eval.episodes, horizon, names)
                    )
                    state.next_eval += cfg.eval.every
                metrics_csv.log(state.step, metrics)
                if extra_logger is not None:
                    extra_logger.log_metrics(metrics, step=state.step)
                last.update(metrics)
                state.next_log += int(cfg.get("log_every", 10_000))
                bar.set_postfix_str(
                    f"{metrics['time/env_steps_per_s']:.0f} steps/s success={last.get('train/success_rate', float('nan')):.2f} "
                    + " ".join(
                        f"{n}={last.get(f'train/reach_{n}', float('nan')):.2f}" for n in names[:-1]
                    )
                    + (
                        f" eval={last['eval/success_rate']:.2f}"
                        if "eval/success_rate" in last
                        else ""
                    ),
                    refresh=False,
                )
            checkpointer.save(state.step)
            if stop["flag"]:
                save_now("SIGTERM")
                break
    finally:
        signal.signal(signal.SIGTERM, prev_handler)
        bar.close()
        collector.shutdown()

    final: dict[str, float] = {}
    if not stop["flag"]:
        if eval_env is not None:
            final = evaluate(eval_env, agent.policy, cfg.eval.episodes, horizon, names)
            metrics_csv.log(state.step, final)
        checkpointer.save(state.step, force=True)
        if learn_reward:
            path = save_reward(
                run_dir / "reward.pt",
                disc,
                observation_key="observation",
                stage_key="stage",
                formulation=rcfg.formulation,
                indicator_names=names[:-1],
                task_family=cfg.task.get("family"),
                env_id=cfg.task.env.get("env_id"),
                steps=state.step,
            )
            print(f"[drs] reward artifact: {path}")
    wall = time.perf_counter() - t_start
    summary = f"[drs] {'stopped by SIGTERM' if stop['flag'] else 'done'}: {state.step} env steps, {wall:.0f} s wall"
    if stop["flag"]:
        summary += f"; continue with the same hydra.run.dir and resume=true ({run_dir})"
    if "eval/success_rate" in final:
        summary += f", final eval success {final['eval/success_rate']:.2f} over {cfg.eval.episodes} episodes"
    print(summary)
    env.close()
    if eval_env is not None:
        eval_env.close()
    return {**last, **final, "step": float(state.step)}
