"""The parts of a run, each built from the composed config (the shape of torchrl's sota ``utils.py``).

:func:`torchrl_drs.trainer.train` calls them top to bottom, in this order (the
order in which they draw from torch's global RNG, so it is part of a seeded run):
:func:`make_env`, :func:`make_reward`, :func:`~torchrl_drs.agents.make_agent`,
:func:`make_replay_buffer`, :func:`make_reward_learning`, :func:`make_checkpointer`,
:func:`restore_or_load_demos`, :func:`make_evaluation`, :func:`make_collector`.
``recipes/quickstart.py`` wires the same builders by hand.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.checkpoint import (
    Checkpoint,
    CheckpointRotation,
    GlobalRNGState,
    RunCheckpointer,
    resolve_checkpoint_path,
)
from torchrl.collectors import Collector
from torchrl.data import ReplayBuffer
from torchrl.envs import EnvBase, TransformedEnv

from torchrl_drs.agents import Agent
from torchrl_drs.artifact import check_compatible, load_reward, save_reward
from torchrl_drs.buffers import DEFAULT_CAPACITY, StageBuffers
from torchrl_drs.config import LEARNED, config_error, env_reward_demos_error
from torchrl_drs.demo_replay import DemoMixedReplay, demo_batch_size, make_demo_replay
from torchrl_drs.early_stop import HeadEarlyStop
from torchrl_drs.envs.family import get_family
from torchrl_drs.metrics import Evaluation
from torchrl_drs.modules import StageDiscriminator
from torchrl_drs.objectives import (
    DiscriminatorLoss,
    NonFiniteSkip,
    check_disc_every,
    discriminator_step,
)
from torchrl_drs.optim import DirectAdam
from torchrl_drs.replay import FilledRowsCheckpointer, GatherStorage, replay_keys
from torchrl_drs.reward import StageRewardTransform
from torchrl_drs.rundir import MANIFEST, check_disk_space, tensor_bytes, write_manifest
from torchrl_drs.stages import StageIndicatorTransform

__all__ = [
    "RewardLearning",
    "learns_reward",
    "make_checkpointer",
    "make_collector",
    "make_env",
    "make_evaluation",
    "make_replay_buffer",
    "make_reward",
    "make_reward_learning",
    "observation_dim",
    "restore_or_load_demos",
    "save_learned_reward",
    "stage_names",
    "updates_per_round",
]


# ----------------------------------------------------------------------------- env
def _indicators(cfg: DictConfig) -> dict[str, Any]:
    if cfg.reward.get("one_stage", False):
        return {}
    return dict(cfg.task.get("indicators") or {})


def stage_names(cfg: DictConfig) -> list[str]:
    """The task's stage names in order, ``"success"`` last (only ``"success"`` for ``reward.one_stage``).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"task": {"indicators": {"grasped": "is_grasped"}},
        ...     "reward": {"one_stage": False}})
        >>> stage_names(cfg)
        ['grasped', 'success']
        >>> cfg.reward.one_stage = True
        >>> stage_names(cfg)
        ['success']
    """
    return [*_indicators(cfg), "success"]


def learns_reward(cfg: DictConfig) -> bool:
    """Whether the run trains a discriminator: ``phase=learn`` with a learned reward (:data:`LEARNED`).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> learns_reward(OmegaConf.create({"phase": "learn", "reward": {"formulation": "drs"}}))
        True
        >>> learns_reward(OmegaConf.create({"phase": "learn", "reward": {"formulation": "stage_offset"}}))
        False
    """
    return cfg.phase == "learn" and cfg.reward.get("formulation") in LEARNED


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
    family = get_family(cfg.task.family) if cfg.task.get("family") else None
    if family is not None and family.env_factory is not None:  # a family of the user's code
        env_cfg = cfg.task.get("env")
        options = dict(
            OmegaConf.to_container(env_cfg, resolve=True)
            if isinstance(env_cfg, DictConfig)
            else (env_cfg or {})
        )
        options.pop("_target_", None)
        clash = sorted(set(options) & set(kwargs))
        if clash:
            raise config_error(
                f"task.env.{clash[0]}",
                options[clash[0]],
                "no value: the trainer passes it",
                f"Drop task.env.{clash[0]}; set {', '.join(clash)} through the run's own keys.",
            )
        base = family.env_factory(**options, **kwargs)
    else:
        base = instantiate(cfg.task.env, **kwargs)
    stages = StageIndicatorTransform(
        _indicators(cfg), success_key=cfg.task.get("success_key", "success")
    )
    if isinstance(base, TransformedEnv):  # an env factory's own transforms come first
        base.append_transform(stages)
        return base
    return TransformedEnv(base, stages)


def observation_dim(env: EnvBase) -> int:
    """Features of the env's ``"observation"`` (stage indicators included).

    Examples:
        >>> from torchrl_drs.envs.navigation import NavigationEnv
        >>> observation_dim(NavigationEnv(2))
        13
    """
    return int(env.observation_spec["observation"].shape[-1])


# -------------------------------------------------------------------------- reward
def make_reward(cfg: DictConfig, env: EnvBase, device: torch.device) -> StageDiscriminator | None:
    """The discriminator behind the stage reward; ``None`` for the env's own reward.

    In the reuse phase a learned reward (:data:`LEARNED`) is loaded from
    ``reward.checkpoint``, checked against ``env`` (stage layout, observation size)
    and frozen. Otherwise a fresh discriminator is built, for the fixed formulations
    too (they read only its stage count).

    Examples:
        >>> from omegaconf import OmegaConf
        >>> from torchrl_drs.envs.navigation import NavigationEnv
        >>> cfg = OmegaConf.create({"phase": "learn", "task": {"indicators": {}},
        ...     "reward": {"formulation": "drs", "one_stage": False, "disc": {"hidden": 8}}})
        >>> disc = make_reward(cfg, NavigationEnv(1), torch.device("cpu"))
        >>> disc.n_stages, disc.trained.tolist()
        (1, [False])
    """
    rcfg = cfg.reward
    if rcfg.formulation is None:
        return None
    if cfg.phase == "reuse" and rcfg.formulation in LEARNED:
        disc, meta = load_reward(rcfg.checkpoint, map_location=device)
        check_compatible(meta, env)
        saved = meta.get("formulation")
        if (saved == "gail_stages") != (rcfg.formulation == "gail_stages"):  # gail.py hook
            raise config_error(
                "reward.formulation",
                rcfg.formulation,
                f"{saved!r}, the formulation {rcfg.checkpoint} was learned with",
                f"Use reward={saved}: an agent-vs-demo (gail_stages) discriminator and DrS "
                "stage heads are different models, not reusable as each other.",
            )
        if (
            saved is not None
            and saved != rcfg.formulation
            and not rcfg.get("allow_formulation_mismatch", False)
        ):
            raise config_error(
                "reward.formulation",
                rcfg.formulation,
                f"{saved!r}, the formulation {rcfg.checkpoint} was learned with",
                f"Use reward={saved} (or set reward.allow_formulation_mismatch=true to reuse "
                "its heads under another formulation on purpose).",
            )
        untrained = [k for k, trained in enumerate(disc.trained.tolist()) if not trained]
        disc.freeze()  # every head done, no gradients; `trained` kept as learned
        print(
            f"[drs] reusing reward {rcfg.checkpoint} (task family {meta.get('task_family')!r}, "
            f"K={meta['n_stages']}, formulation {saved!r}), frozen"
        )
        if untrained:
            print(
                f"[drs] note: head(s) {untrained} of this reward never trained (no data reached "
                "them while it was learned): their reward term is 0 (the stage offset alone)",
                file=sys.stderr,
            )
        return disc
    hidden = (rcfg.get("disc") or {}).get("hidden", 32)  # unused by fixed formulations
    if rcfg.formulation == "gail_stages":  # gail.py hook
        from torchrl_drs.gail import GAILDiscriminator

        return GAILDiscriminator(observation_dim(env), len(stage_names(cfg)), hidden).to(device)
    return StageDiscriminator(observation_dim(env), len(stage_names(cfg)), hidden=hidden).to(device)


def save_learned_reward(
    cfg: DictConfig, discriminator: StageDiscriminator, path: Path, steps: int | None = None
) -> Path:
    """Writes the reward artifact (``reward.pt``) of a learning run: weights and the task's stage layout.

    Examples:
        >>> path = save_learned_reward(cfg, disc, run_dir / "reward.pt", steps=800)  # doctest: +SKIP
    """
    return save_reward(
        path,
        discriminator,
        observation_key="observation",
        stage_key="stage",
        formulation=cfg.reward.formulation,
        indicator_names=stage_names(cfg)[:-1],
        task_family=cfg.task.get("family"),
        env_id=OmegaConf.select(cfg, "task.env.env_id"),
        steps=steps,
        **({"weight": float(cfg.reward.weight)} if cfg.reward.formulation == "gail_stages" else {}),
    )


@dataclass
class RewardLearning:
    """What the learning phase adds to the loop: stage buffers, the discriminator's loss and optimiser, head early stop.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> disc = StageDiscriminator(3, 1)
        >>> learning = RewardLearning(disc, StageBuffers(1), DiscriminatorLoss(disc),
        ...     torch.optim.Adam(disc.parameters()), HeadEarlyStop(1, min_episodes=1), batch_size=4)
        >>> batch = TensorDict(next=TensorDict(observation=torch.randn(2, 2, 3),
        ...     stage=torch.tensor([[[0], [0]], [[0], [1]]]),
        ...     done=torch.tensor([[[False], [True]], [[False], [True]]]), batch_size=[2, 2]),
        ...     batch_size=[2, 2])
        >>> learning.route(batch)  # the highest stage of each finished episode
        tensor([0, 1])
        >>> recorded = []
        >>> _ = learning.step(lambda key, value: recorded.append(key))
        >>> recorded
        ['disc/accuracy_head0']
        >>> learning.end_window()
        {'disc/head0_done': 0.0, 'disc/buffer0': 2.0, 'disc/buffer1': 2.0, 'disc/saturated_head0': 0.0}
    """

    discriminator: StageDiscriminator
    buffers: StageBuffers
    loss: DiscriminatorLoss
    optimizer: torch.optim.Optimizer
    early_stop: HeadEarlyStop
    batch_size: int  # success and failure states per head per step
    every: int = 1  # agent updates per discriminator step (reward.disc.every)
    _warned: set[int] = field(default_factory=set)  # heads whose saturation was reported
    _guard: NonFiniteSkip = field(default_factory=lambda: NonFiniteSkip(("loss_discriminator",)))

    def __post_init__(self) -> None:
        check_disc_every("RewardLearning", self.every)

    def route(self, batch: TensorDictBase) -> torch.Tensor:
        """Routes the batch's finished episodes into the stage buffers and counts their stages for early stop."""
        highest = self.buffers.extend(batch)
        self.early_stop.update(highest)
        return highest

    def step(self, record: Callable[[str, Any], None] | None = None) -> TensorDictBase | None:
        """One :func:`~torchrl_drs.objectives.discriminator_step`; ``record`` gets each active head's accuracy.

        A non-finite loss raises at once on the CPU, or skips its step on the device
        (:meth:`check_finite` raises); see :class:`~torchrl_drs.objectives.NonFiniteSkip`.
        """
        out = discriminator_step(
            self.loss, self.optimizer, self.buffers, self.batch_size, guard=self._guard
        )
        # NaN for an inactive head (the window leaves it out): no read-back per step
        if out is not None and record is not None:
            for k, accuracy in enumerate(out["accuracy_per_head"].unbind()):
                record(f"disc/accuracy_head{k}", accuracy)
        return out

    def check_finite(self) -> None:
        """Raises :class:`FloatingPointError` if a step since the last call had a non-finite loss (one read)."""
        self._guard.check()

    def end_window(self, window: Mapping[str, float] | None = None) -> dict[str, float]:
        """Judges head early stop on the window's episodes; returns the heads' states and buffer sizes.

        Also ``disc/saturated_head<k>``: the share of the agent's states (those of its
        episodes that did not pass stage ``k``, head ``k``'s failure side, 256 sampled)
        where head ``k``'s reward term sits at its floor (``tanh(D_k) < -0.99``,
        :func:`~torchrl_drs.diagnostics.head_saturation`). When a trained head is
        saturated on more than 90% of them while no episode of the window (``window``'s
        ``train/reach_*``) passed its stage, a one-line warning says what that means,
        once per head and run.
        """
        from torchrl_drs.diagnostics import (
            head_saturation,
            passed_stage,
            run_draws_kept,
            warn_if_flat,
        )

        self.early_stop.end_window()
        self.early_stop.apply(self.discriminator)
        disc, n = self.discriminator, self.discriminator.n_stages
        out = {
            **{f"disc/head{k}_done": float(disc.done[k]) for k in range(n)},
            **{f"disc/buffer{j}": float(s) for j, s in enumerate(self.buffers.sizes)},
        }
        has = self.buffers.has_data()
        if not bool(has.any()):
            return out
        window = window or {}
        with run_draws_kept(self.buffers.device):
            failures = self.buffers.sample(256)["failure", "observation"]
        for k in range(n):
            if not bool(has[k]):
                continue
            share = float(head_saturation(disc, failures[k])[k])
            out[f"disc/saturated_head{k}"] = share
            warn_if_flat(k, share, passed_stage(window, k), "discriminator head", self._warned)
        return out

    def checkpoint_components(self) -> dict[str, Any]:
        """What a run checkpoint holds of the learning phase (names kept across versions: resume reads them)."""
        return {
            "discriminator": self.discriminator,
            "disc_optimizer": self.optimizer,
            "stage_buffers": self.buffers,
            "early_stop": self.early_stop,
        }


def make_reward_monitor(
    cfg: DictConfig, reward: StageDiscriminator | None, replay_buffer: ReplayBuffer
) -> Any:
    """A :class:`~torchrl_drs.diagnostics.FrozenRewardMonitor` for a reuse run on frozen DrS heads; else ``None``.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> from torchrl.data import LazyTensorStorage
        >>> cfg = OmegaConf.create({"phase": "reuse", "reward": {"formulation": "drs"}})
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(8))
        >>> type(make_reward_monitor(cfg, StageDiscriminator(3, 2), rb)).__name__
        'FrozenRewardMonitor'
        >>> make_reward_monitor(OmegaConf.merge(cfg, {"phase": "learn"}), StageDiscriminator(3, 2), rb)
    """
    from torchrl_drs.diagnostics import FrozenRewardMonitor

    # drs only: sum_tanh adds every head at every state, so a head's floor is not a flat reward
    if cfg.phase != "reuse" or cfg.reward.formulation != "drs":
        return None
    if not isinstance(reward, StageDiscriminator):
        return None
    return FrozenRewardMonitor(reward, replay_buffer)


def stage_buffer_capacity(cfg: DictConfig) -> int:
    """Rows per stage buffer: ``reward.disc.capacity``, or the run's budget when null.

    No buffer can receive more agent rows than ``total_steps``; the top one also holds
    the demos (counted from ``reward.disc.demo_rows``, default 200k). Capped at the
    paper's 2M. A torchrl storage on a GPU allocates its rows up front, so this is
    what the run costs in memory there.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> stage_buffer_capacity(OmegaConf.create({"total_steps": 300_000, "reward": {"disc": {}}}))
        500000
    """
    dcfg = cfg.reward.get("disc") or {}
    if dcfg.get("capacity"):
        return int(dcfg.capacity)
    return min(DEFAULT_CAPACITY, int(cfg.total_steps) + int(dcfg.get("demo_rows") or 200_000))


def make_reward_learning(
    cfg: DictConfig, discriminator: StageDiscriminator | None, device: torch.device
) -> RewardLearning | None:
    """Stage buffers, loss, fused Adam and head early stop from ``reward.disc``; ``None`` unless :func:`learns_reward`.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"phase": "learn", "reward": {"formulation": "drs", "disc": {
        ...     "lr": 3e-4, "batch_size": 64, "threshold": 0.95, "min_episodes": 20, "capacity": 100}}})
        >>> learning = make_reward_learning(cfg, StageDiscriminator(3, 2), torch.device("cpu"))
        >>> learning.buffers.n_stages, learning.batch_size
        (2, 64)
    """
    if discriminator is None or not learns_reward(cfg):
        return None
    if cfg.reward.formulation == "gail_stages":  # gail.py hook: same interface as RewardLearning
        from torchrl_drs.gail import make_gail_learning

        return make_gail_learning(cfg, discriminator, device)
    dcfg = cfg.reward.disc
    n_stages = discriminator.n_stages
    return RewardLearning(
        discriminator=discriminator,
        buffers=StageBuffers(n_stages, capacity=stage_buffer_capacity(cfg), device=device),
        loss=DiscriminatorLoss(discriminator),
        optimizer=DirectAdam(discriminator.parameters(), lr=dcfg.lr),  # fused, bitwise torch's
        early_stop=HeadEarlyStop(
            n_stages, threshold=dcfg.threshold, min_episodes=dcfg.min_episodes
        ),
        batch_size=int(dcfg.batch_size),
        every=dcfg.get("every", 1),  # checked, not truncated
    )


# -------------------------------------------------------------------------- replay
def replay_capacity(cfg: DictConfig, resume_path: Path | None = None) -> int:
    """Rows of the replay buffer: ``algo.replay.buffer_size``, or ``total_steps`` when null.

    A resumed run keeps the capacity its checkpoint was saved with (the storage is
    restored as saved), even when it extends ``total_steps``: beyond it the buffer
    overwrites its oldest rows. (A checkpoint written before ``algo.replay`` existed
    holds ``algo.buffer_size``.)

    Examples:
        >>> from omegaconf import OmegaConf
        >>> replay_capacity(OmegaConf.create({"total_steps": 1000,
        ...     "algo": {"replay": {"buffer_size": None}}}))
        1000
    """
    size = int(cfg.algo.replay.get("buffer_size") or cfg.total_steps)
    if resume_path is None:
        return size
    path = resolve_checkpoint_path(resume_path)
    saved_size = _saved_replay_capacity(path)
    if saved_size is None:  # no storage files to read it from: the saved config's
        saved = Checkpoint.read_component(path, "config")
        saved_replay = saved["algo"].get("replay", saved["algo"])
        saved_size = int(saved_replay.get("buffer_size") or saved["total_steps"])
    if saved_size != size:
        print(f"[drs] resume: keeping the saved replay capacity {saved_size} (config asks {size})")
    return saved_size


def _saved_replay_capacity(checkpoint: Path) -> int | None:
    """The capacity of the replay storage a checkpoint holds, read from its files.

    Not from the saved config: a run resumed with a larger ``total_steps`` keeps its
    storage's capacity but saves the new config, so the config of its checkpoints no
    longer says the storage's size (a second resume then failed to load the storage).
    """
    import json

    record = Checkpoint.manifest(checkpoint)["components"].get("replay_buffer")
    if not record:
        return None
    storage = Path(checkpoint) / record["path"] / "storage"
    try:
        meta = json.loads((storage / "storage_metadata.json").read_text())
        size = (meta.get("metadata") or {}).get("max_size")  # FilledRowsCheckpointer's
        if size is None:  # torchrl's layout: the memory-mapped storage at full size
            size = json.loads((storage / "meta.json").read_text())["shape"][0]
        return int(size)
    except (OSError, KeyError, IndexError, ValueError):
        return None


def make_replay_buffer(
    cfg: DictConfig,
    reward: StageDiscriminator | None,
    device: torch.device,
    resume_path: Path | None = None,
) -> ReplayBuffer:
    """The agent's replay buffer (:func:`replay_capacity` rows); with a stage reward, it is recomputed at sample time.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"total_steps": 100, "reward": {"formulation": "drs"},
        ...     "algo": {"replay": {"buffer_size": None, "batch_size": 8}}})
        >>> rb = make_replay_buffer(cfg, StageDiscriminator(3, 1), torch.device("cpu"))
        >>> type(rb.transform[0]).__name__
        'StageRewardTransform'
    """
    batch_size = cfg.algo.replay.batch_size  # less the demo rows of algo.demo_ratio
    rb = ReplayBuffer(
        storage=GatherStorage(replay_capacity(cfg, resume_path), device=device),
        batch_size=batch_size - demo_batch_size(batch_size, cfg.algo.get("demo_ratio", 0.0)),
        checkpointer=FilledRowsCheckpointer(),  # torchrl's writes the whole capacity
    )
    transform = make_reward_transform(cfg, reward)
    if transform is not None:
        rb.append_transform(transform)
    return rb


def make_reward_transform(cfg: DictConfig, reward: StageDiscriminator | None) -> Any:
    """The replay buffer's sample-time reward over ``reward``; ``None`` for the env's own reward.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.create({"reward": {"formulation": "semi_sparse"}})
        >>> type(make_reward_transform(cfg, StageDiscriminator(3, 1))).__name__
        'StageRewardTransform'
    """
    if reward is None:
        return None
    if cfg.reward.formulation == "gail_stages":  # gail.py hook
        from torchrl_drs.gail import GAILStageRewardTransform

        return GAILStageRewardTransform(reward, weight=cfg.reward.weight)
    return StageRewardTransform(reward, formulation=cfg.reward.formulation)


def make_demo_sampling(
    cfg: DictConfig,
    env: EnvBase,
    agent: Agent,
    replay_buffer: ReplayBuffer,
    reward: StageDiscriminator | None,
) -> ReplayBuffer | DemoMixedReplay:
    """What the updates sample from: ``replay_buffer``, or with ``algo.demo_ratio > 0`` a :class:`~torchrl_drs.demo_replay.DemoMixedReplay` of it and ``cfg.demos``.

    The demos are read from their file at every start, a resumed run's included
    (they are not in the run checkpoint: the file is the record).

    Examples:
        >>> make_demo_sampling(cfg, env, agent, rb, reward) is rb  # algo.demo_ratio=0  # doctest: +SKIP
        True
    """
    batch_size, ratio = cfg.algo.replay.batch_size, cfg.algo.get("demo_ratio", 0.0)
    if not ratio:
        return replay_buffer
    env_reward = cfg.reward.get("formulation") is None  # the demos' recorded env reward
    mixed = make_demo_replay(
        load_demos(cfg, observation_dim(env), env_reward=env_reward),
        env,
        replay_buffer,
        replay_keys(getattr(agent, "loss", None), replay_buffer),
        make_reward_transform(cfg, reward),
        batch_size=demo_batch_size(batch_size, ratio),
        success_key=cfg.task.get("success_key", "success"),
    )
    print(
        f"[drs] {len(mixed.demo_buffer)} demo transitions -> the agent's replay "
        f"({mixed.demo_buffer.batch_size} of {batch_size} rows per update, algo.demo_ratio={ratio})"
    )
    return mixed


# ----------------------------------------------------------------------- checkpoint
class _ManifestRotation(CheckpointRotation):
    """torchrl's rotation, with the new checkpoint's manifest written before anything is pruned.

    torchrl's ``save`` publishes the checkpoint, then prunes; pruning here first records
    the newest checkpoint (:func:`torchrl_drs.rundir.write_manifest`), then keeps the
    newest ``keep_last`` checkpoints that have a manifest and removes the rest (an
    unrecorded one, left by a kill before its manifest, is never verified and is not
    counted). torchrl has no hook between publication and pruning; ``_all_records``,
    ``_latest_per_step`` and ``_remove_atomically`` are its own helpers.
    """

    _saving: int | None = None  # the step ``save`` is publishing

    def save(self, checkpoint: Checkpoint, *, step: int, **kwargs: Any) -> Path:
        # before writing: a memory-mapped write to a full disk kills the process silently
        need = tensor_bytes(dict(checkpoint.components))
        check_disk_space(self.directory, need, f"the checkpoint at step {step}")
        self._saving = step
        try:
            return super().save(checkpoint, step=step, **kwargs)  # publishes, then prunes
        finally:
            self._saving = None

    def prune(self) -> tuple[Path, ...]:
        records = self._latest_per_step(self._all_records())
        for record in records:
            if record.step == self._saving:  # the checkpoint ``save`` just published
                write_manifest(record.path)
        recorded = [r for r in records if (r.path / MANIFEST).is_file()]
        keep = {r.path for r in recorded[-self.keep_last :]}
        removed = []
        for record in self._all_records():
            if record.path not in keep:
                self._remove_atomically(record.path)
                removed.append(record.path)
        return tuple(removed)


class VerifiedCheckpointer(RunCheckpointer):
    """torchrl's :class:`~torchrl.checkpoint.RunCheckpointer` that records what each checkpoint holds.

    Each checkpoint gets its manifest (every file's size and CRC-32,
    :func:`torchrl_drs.rundir.write_manifest`; torchrl records none) as soon as torchrl
    has published it and before older ones are pruned, so a kill at any moment leaves
    at least one checkpoint a resume (:func:`torchrl_drs.rundir.find_intact_checkpoint`)
    can verify.

    Examples:
        >>> import tempfile
        >>> from torchrl_drs.rundir import find_intact_checkpoint, verify_checkpoint
        >>> d = Path(tempfile.mkdtemp())
        >>> ckpt = VerifiedCheckpointer(Checkpoint(net=torch.nn.Linear(2, 1)), directory=d,
        ...                             interval=10, keep_last=2)
        >>> for step in (10, 20, 30):
        ...     _ = ckpt.save(step)
        >>> sorted(p.name for p in d.iterdir())  # the newest two, each with its manifest
        ['checkpoint-000000000020', 'checkpoint-000000000030']
        >>> newest = find_intact_checkpoint(d)
        >>> newest.name, verify_checkpoint(newest)
        ('checkpoint-000000000030', [])
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.rotation is not None:
            self.rotation = _ManifestRotation(
                self.rotation.directory, keep_last=self.rotation.keep_last
            )


def make_checkpointer(
    cfg: DictConfig,
    directory: Path,
    agent: Agent,
    replay_buffer: ReplayBuffer,
    run_state: Any,
    learning: RewardLearning | None = None,
    resume_path: Path | None = None,
) -> RunCheckpointer:
    """torchrl's rotating run checkpointer over everything a resumed run needs.

    The component names (the agent's own, ``replay_buffer``, ``run_state``, ``rng``,
    ``config`` and, when learning a reward, ``discriminator``, ``disc_optimizer``,
    ``stage_buffers``, ``early_stop``) are what a resume reads back: keep them.

    Examples:
        >>> ckpt = make_checkpointer(cfg, run_dir / "checkpoints", agent, rb, state, learning)  # doctest: +SKIP
    """
    components: dict[str, Any] = {
        **agent.checkpoint_components(),
        "replay_buffer": replay_buffer,
        "run_state": run_state,
        "rng": GlobalRNGState(),
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    if learning is not None:
        components.update(learning.checkpoint_components())
    return VerifiedCheckpointer(
        Checkpoint(**components),
        directory=directory,
        interval=cfg.checkpoint.every,
        keep_last=cfg.checkpoint.get("keep_last", 2),
        resume_path=resume_path,
        optional=("logger",),
    )


def load_demos(cfg: DictConfig, obs_dim: int, env_reward: bool = False) -> TensorDictBase:
    """The success demos of ``cfg.demos`` (.pkl reference format, ManiSkill .h5, or a .pt TensorDict).

    ``env_reward=True`` also reads the env's reward of every demo step, in the run's
    ``reward.env_reward_mode`` (``("next", "reward")``; ManiSkill ``.h5`` files only,
    see :func:`~torchrl_drs.demos.load_maniskill_demos`).

    Examples:
        >>> demos = load_demos(cfg, observation_dim(env))  # doctest: +SKIP
    """
    from torchrl_drs.demos import load_maniskill_demos, load_reference_demos

    path = str(cfg.demos)
    if env_reward and not path.endswith(".h5"):
        raise env_reward_demos_error(cfg)
    if path.endswith(".pkl"):
        demos = load_reference_demos(path)
    elif path.endswith(".h5"):
        demos = load_maniskill_demos(
            path,
            _indicators(cfg),
            success_key=cfg.task.get("success_key", "success"),
            reward_mode=cfg.reward.env_reward_mode if env_reward else None,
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
        raise config_error(
            "demos",
            path,
            f"observations with {obs_dim} features (this env's layout)",
            f"The file has {got}.",
        )
    return demos


def restore_or_load_demos(
    cfg: DictConfig,
    checkpointer: RunCheckpointer,
    run_state: Any,
    env: EnvBase,
    learning: RewardLearning | None,
    device: torch.device,
) -> bool:
    """Restores the checkpoint a resumed run points at, or else puts ``demos`` into the top stage buffer.

    A resumed run reseeds its envs (``seed + 7919 * resumes``) and drops the stage
    buffers' episodes in flight (the envs restart). Returns whether it resumed.

    Examples:
        >>> resumed = restore_or_load_demos(cfg, checkpointer, state, env, learning, device)  # doctest: +SKIP
    """
    try:
        restored = checkpointer.restore(map_location=device)
    except ValueError as err:
        if "parameter group" not in str(err) or learning is None:
            raise
        raise RuntimeError(
            f"cannot resume {checkpointer.resume_path}: its discriminator optimiser state "
            f"does not fit this version ({err}). Run checkpoints written before 0.2 hold one "
            "stacked parameter per layer for all heads; since 0.2 each head has its own "
            "(and its own Adam state). Fix: finish that run with the version that started "
            "it, or start over (its reward.pt artifacts still load)."
        ) from err
    if restored:
        run_state.resumes += 1
        if learning is not None:
            learning.buffers.drop_pending()  # the envs restart: episodes in flight are lost
        print(f"[drs] resumed from {checkpointer.resume_path} at env step {run_state.step}")
        env.set_seed(cfg.seed + 7919 * run_state.resumes)
        return True
    if learning is not None and cfg.get("demos"):
        n = learning.buffers.add_demos(load_demos(cfg, observation_dim(env)))
        where = (
            "the GAIL discriminator's positives"
            if cfg.reward.formulation == "gail_stages"
            else f"stage buffer B_{learning.discriminator.n_stages}"
        )
        print(f"[drs] {n} demo states -> {where}")
    return False


# ------------------------------------------------------------------- collect, eval
def updates_per_round(cfg: DictConfig) -> int:
    """Agent updates per training round: ``algo.collector.train_every * algo.utd``, at least one.

    Examples:
        >>> from omegaconf import OmegaConf
        >>> updates_per_round(OmegaConf.create({"algo": {"collector": {"train_every": 64},
        ...     "utd": 0.5}}))
        32
    """
    return max(1, int(round(cfg.algo.collector.train_every * cfg.algo.utd)))


def make_collector(cfg: DictConfig, env: EnvBase, agent: Agent, step: int = 0) -> Collector:
    """A collector of ``algo.collector.train_every`` env steps per batch, from ``step`` to ``total_steps`` rounded up to a whole batch.

    Random actions until ``algo.collector.learning_starts``; the collector shares the
    agent's policy module (no copy to sync).

    Examples:
        >>> collector = make_collector(cfg, env, agent, step=state.step)  # doctest: +SKIP
    """
    schedule = cfg.algo.collector
    batch = schedule.train_every

    # The collector works in whole batches: it stops at the first batch boundary at or
    # past total_frames and acts at random in every batch that starts before
    # init_random_frames. Passing those boundaries ourselves collects the same frames
    # without torchrl's two "not a multiple of frames_per_batch" warnings on each run.
    def whole_batches(frames: int) -> int:
        return -(-frames // batch) * batch

    return Collector(
        env,
        agent.policy,
        frames_per_batch=batch,
        total_frames=whole_batches(max(cfg.total_steps - step, batch)),
        init_random_frames=whole_batches(max(0, schedule.learning_starts - step)),
        auto_register_policy_transforms=False,
    )


def make_evaluation(cfg: DictConfig, policy: Any) -> Evaluation | None:
    """The periodic evaluation of ``eval.*`` on its own envs (seed + 10000); ``None`` when ``eval.episodes=0``.

    Examples:
        >>> evaluation = make_evaluation(cfg, agent.policy)  # doctest: +SKIP
    """
    if not cfg.eval.episodes:
        return None
    env = make_env(cfg, int(cfg.eval.get("num_envs", 1)), seed=cfg.seed + 10_000)
    horizon = int(cfg.task.get("horizon") or 100)
    return Evaluation(env, policy, cfg.eval.episodes, cfg.eval.every, horizon, stage_names(cfg))
