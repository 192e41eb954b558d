"""Looking at a learned reward: what ``drs-inspect`` computes, draws and reports.

:func:`inspect_artifact` loads a reward artifact (``reward.pt``), rebuilds its task
family's env from a task config, runs the reward over demos (when given) and over
episodes of a policy (uniform random actions by default, or a trained run's agent),
and writes

- ``reward.png``: the learned reward per step along those episodes (demos left,
  policy right), each step coloured by its stage, the stage bands drawn behind;
- ``inspect.md``: per head, how many policy and demo states are at its stage, the
  share of them where its reward term is at its floor (:func:`~torchrl_drs.
  diagnostics.head_saturation`), its logits there, whether the reward rises
  within each stage along the policy's episodes and along the demos, how many of the
  policy's episodes got past each stage; one ``WARNING`` line per head saturated on
  more than 90 % of the policy's states at its stage (the reward is flat there: no
  gradient).

The module is named ``inspection`` so that it does not shadow the standard
library's ``inspect`` inside the package.

Examples:
    >>> sorted(POLICIES)
    ['random']
    >>> stage_band(0, 3)  # the DrS reward at stage 0 of 3
    (-2.111..., -1.888...)
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from torchrl_drs.artifact import RewardCompatibilityError, check_compatible, load_reward
from torchrl_drs.diagnostics import (
    episodes_padded,
    first_row_separability,
    first_rows,
    head_logit_range,
    head_saturation,
    reward_rises,
)
from torchrl_drs.modules import StageDiscriminator
from torchrl_drs.reward import stage_reward
from torchrl_drs.rollouts import rollout_first_episodes

__all__ = [
    "POLICIES",
    "SATURATION_WARNING",
    "EpisodeRewards",
    "InspectionReport",
    "agent_policy",
    "compose_task_config",
    "inspect_artifact",
    "plot_rewards",
    "random_policy",
    "rollout_episodes",
    "stage_band",
    "tasks_of_family",
]

#: A head saturated on more than this share of the policy's states gets a WARNING line.
SATURATION_WARNING = 0.9


# ------------------------------------------------------------------------ policies
def random_policy(env: EnvBase) -> Callable[[TensorDictBase], TensorDictBase]:
    """Uniform random actions from the env's action spec (torch's global RNG).

    Examples:
        >>> from torchrl_drs.envs.toy.point_pick_place import PointPickPlaceEnv
        >>> env = PointPickPlaceEnv(num_envs=2, seed=0)
        >>> random_policy(env)(env.reset())["action"].shape
        torch.Size([2, 3])
    """

    def policy(td: TensorDictBase) -> TensorDictBase:
        return env.rand_action(td)

    return policy


#: ``--policy`` name -> a factory ``env -> policy`` (a policy maps a TensorDict to one
#: with an ``"action"``). Add an entry to inspect with another policy; a run directory
#: instead of a name inspects that run's trained agent (:func:`agent_policy`).
POLICIES: dict[str, Callable[[EnvBase], Callable[[TensorDictBase], TensorDictBase]]] = {
    "random": random_policy,
}


def agent_policy(
    run_dir: str | os.PathLike, family: str | None = None
) -> Callable[[EnvBase], Callable[[TensorDictBase], TensorDictBase]]:
    """A factory ``env -> policy``: the greedy action of run ``run_dir``'s trained agent.

    The agent is read once (:func:`~torchrl_drs.agents.load_agent`: its newest intact
    checkpoint, tensors only) and acts on the env's ``"observation"`` under
    ``ExplorationType.DETERMINISTIC`` (SAC: the mean action), as the trainer's greedy
    evaluation does. Inspecting a reward along a trained agent's episodes shows whether
    it rises where that agent makes progress (e.g. along a dense-reward agent's approach
    to the object), which random actions rarely reach.

    Args:
        run_dir: a ``drs-learn`` / ``drs-reuse`` run directory with a checkpoint.
        family (str, optional): the task family being inspected; a run of another
            family is refused.

    Raises:
        FileNotFoundError: no checkpoint under ``run_dir``.
        ValueError: the run trained on another task family.

    Examples:
        >>> factory = agent_policy("outputs/reuse/2026-01-01/12-00-00")  # doctest: +SKIP
        >>> factory(env)(env.reset())["action"].shape  # doctest: +SKIP
        torch.Size([16, 7])
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_drs.agents import load_agent

    agent, run_cfg = load_agent(run_dir)
    trained_on = run_cfg.task.get("family")
    if family is not None and trained_on != family:
        raise ValueError(
            f"policy={str(run_dir)!r}: that run trained on task family {trained_on!r}, not "
            f"{family!r}. Fix: pass a run of a {family} task, or a policy name "
            f"({', '.join(sorted(POLICIES))})."
        )
    actor = agent.policy

    def factory(env: EnvBase) -> Callable[[TensorDictBase], TensorDictBase]:
        def policy(td: TensorDictBase) -> TensorDictBase:
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                return actor(td)

        return policy

    return factory


# ------------------------------------------------------------------------ episodes
@dataclass
class EpisodeRewards:
    """Episodes as padded ``[E, T]`` tensors (``valid`` marks the real steps).

    Attributes:
        obs: next observations ``[E, T, obs_dim]``.
        stage: their stages ``[E, T]`` (int64; ``-1`` at padding).
        reward: the learned reward ``[E, T]`` (NaN at padding).
        valid: bool ``[E, T]``.

    Examples:
        >>> disc = StageDiscriminator(obs_dim=4, n_stages=2).mark_all_trained()
        >>> valid = torch.tensor([[True, True, True], [True, True, False]])  # 3 and 2 steps
        >>> ep = EpisodeRewards.from_padded(disc, torch.zeros(2, 3, 4),
        ...                                 torch.tensor([[0, 1, 2], [0, 0, 0]]), valid)
        >>> ep.n_episodes, ep.stage.tolist(), ep.reward.isnan().tolist()
        (2, [[0, 1, 2], [0, 0, -1]], [[False, False, False], [False, False, True]])
        >>> ep.reward[0, 2].item()  # stage K: success, exactly -1
        -1.0
        >>> obs, stage = ep.states()
        >>> obs.shape, stage.tolist()
        (torch.Size([5, 4]), [0, 1, 2, 0, 0])
    """

    obs: torch.Tensor
    stage: torch.Tensor
    reward: torch.Tensor
    valid: torch.Tensor

    @property
    def n_episodes(self) -> int:
        return int(self.obs.shape[0])

    def states(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The real steps, flat: ``(obs [N, obs_dim], stage [N])``."""
        return self.obs[self.valid], self.stage[self.valid]

    @classmethod
    def from_padded(
        cls,
        disc: StageDiscriminator,
        obs: torch.Tensor,
        stage: torch.Tensor,
        valid: torch.Tensor,
        formulation: str = "drs",
    ) -> EpisodeRewards:
        """Rewards the steps with ``disc`` (``stage_reward``); padding gets NaN / ``-1``."""
        stage = torch.where(valid, stage.reshape(valid.shape).long(), -1)
        reward = stage_reward(disc, obs, stage.clamp_min(0), formulation).squeeze(-1)
        reward = torch.where(valid, reward, torch.full_like(reward, math.nan))
        return cls(obs, stage, reward, valid)

    @classmethod
    def from_demos(
        cls, disc: StageDiscriminator, demos: TensorDictBase, formulation: str = "drs"
    ) -> EpisodeRewards:
        """From a flat demo TensorDict (``("next", "observation")``, ``("next", "stage")``,
        ``"episode"``, rows of an episode contiguous and in time order)."""
        episode = demos["episode"].reshape(-1)
        obs = episodes_padded(demos["next", "observation"].float(), episode, fill=0.0)
        stage = episodes_padded(demos["next", "stage"].reshape(-1).long(), episode, fill=-1)
        return cls.from_padded(disc, obs, stage, stage >= 0, formulation)


def rollout_episodes(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    episodes: int,
    horizon: int,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The first episode of every env of a batched env, ``episodes`` of them in all.

    Rolls ``horizon`` steps per round (rounds until enough episodes) and keeps each
    env's steps up to and including its first ``done``
    (:func:`~torchrl_drs.rollouts.rollout_first_episodes`; the env's models are left
    as it loads them).

    Returns:
        ``(next observations [E, T, obs_dim], next stages [E, T], valid [E, T])``.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_drs import StageIndicatorTransform
        >>> from torchrl_drs.envs.toy.point_pick_place import FAMILY, PointPickPlaceEnv
        >>> env = TransformedEnv(PointPickPlaceEnv(num_envs=2, seed=0, max_steps=5),
        ...                      StageIndicatorTransform(dict(FAMILY.indicators)))
        >>> obs, stage, valid = rollout_episodes(env, random_policy(env), 3, horizon=5)
        >>> obs.shape, valid.sum(-1).tolist()
        (torch.Size([3, 5, 12]), [5, 5, 5])
    """
    eps = rollout_first_episodes(
        env,
        policy,
        episodes,
        horizon,
        keys=[("next", "observation"), ("next", "stage")],
        new_models=False,
    )
    stage = eps.rollout["next", "stage"].reshape(eps.valid.shape).long()
    return eps.rollout["next", "observation"].float(), stage, eps.valid


# ---------------------------------------------------------------------- the picture
def stage_band(k: int, n_stages: int, formulation: str = "drs") -> tuple[float, float] | None:
    """The reward's range at stage ``k`` (``None`` where the formulation has no bands).

    DrS (``"drs"``): ``[(3k - 1) / (3K) - 2, (3k + 1) / (3K) - 2]`` below success,
    exactly ``-1`` at ``k = K``; ``"stage_offset"``: ``k / K - 2``; ``"semi_sparse"``: ``k``;
    ``"sparse_stages"``: ``1`` at ``k = K``, else ``0``.

    Examples:
        >>> stage_band(3, 3), stage_band(1, 2, "stage_offset"), stage_band(0, 2, "sum_tanh")
        ((-1.0, -1.0), (-1.5, -1.5), None)
        >>> stage_band(1, 2, "sparse_stages"), stage_band(2, 2, "sparse_stages")
        ((0.0, 0.0), (1.0, 1.0))
    """
    if formulation == "drs":
        if k == n_stages:
            return (-1.0, -1.0)
        return ((3 * k - 1) / (3 * n_stages) - 2.0, (3 * k + 1) / (3 * n_stages) - 2.0)
    if formulation == "stage_offset":
        return (k / n_stages - 2.0,) * 2
    if formulation == "semi_sparse":
        return (float(k),) * 2
    if formulation == "sparse_stages":
        return (float(k == n_stages),) * 2
    return None


def _stage_colors(n_stages: int) -> list[Any]:
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    return [cmap(k / max(n_stages, 1)) for k in range(n_stages + 1)]


def plot_rewards(
    path: str | os.PathLike,
    panels: Sequence[tuple[str, EpisodeRewards]],
    stage_names: Sequence[str],
    formulation: str = "drs",
    title: str = "",
    notes: dict[str, Sequence[str]] | None = None,
) -> Path:
    """Writes a PNG: the reward per step of each panel's episodes, coloured by stage.

    One panel per ``(label, episodes)``, side by side, same y axis. Each episode is a
    thin grey line with a dot per step in its stage's colour; the stage bands
    (:func:`stage_band`) are drawn behind as horizontal bands in the same colours.

    Args:
        path: the PNG to write.
        panels: ``(label, EpisodeRewards)`` pairs.
        stage_names: the ``K`` stage names (success last); stage ``k`` is drawn as
            "k: before <name k>", stage ``K`` as "K: success".
        formulation (str): the artifact's reward formulation (for the bands).
        title (str): the figure's title.
        notes (dict, optional): panel label -> lines written in red inside that panel
            (e.g. which heads are saturated there).

    Examples:
        >>> import tempfile
        >>> disc = StageDiscriminator(obs_dim=4, n_stages=2).mark_all_trained()
        >>> ep = EpisodeRewards.from_padded(disc, torch.randn(2, 5, 4),
        ...     torch.tensor([[0, 0, 1, 1, 2], [0, 0, 0, 1, 1]]), torch.ones(2, 5, dtype=torch.bool))
        >>> png = plot_rewards(Path(tempfile.mkdtemp()) / "reward.png", [("random policy", ep)],
        ...                    ["grasped", "success"], title="a toy reward",
        ...                    notes={"random policy": ["head 0: at its floor on 95% of stage-0 states"]})
        >>> png.name, png.stat().st_size > 0
        ('reward.png', True)
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    n_stages = len(stage_names)
    colors = _stage_colors(n_stages)
    fig, axes = plt.subplots(
        1, len(panels), figsize=(6.0 * len(panels), 4.5), sharey=True, squeeze=False
    )
    for ax, (label, ep) in zip(axes[0], panels, strict=True):
        for k in range(n_stages + 1):
            band = stage_band(k, n_stages, formulation)
            if band is None:
                continue
            lo, hi = band
            if hi > lo:
                ax.axhspan(lo, hi, color=colors[k], alpha=0.12, lw=0)
            else:
                ax.axhline(lo, color=colors[k], alpha=0.5, lw=1.0, ls="--")
        steps = torch.arange(ep.reward.shape[1]).expand_as(ep.reward)
        ax.plot(steps.T.numpy(), ep.reward.T.numpy(), color="0.6", lw=0.6, alpha=0.7)
        x, y, s = steps[ep.valid], ep.reward[ep.valid], ep.stage[ep.valid]
        ax.scatter(x.numpy(), y.numpy(), c=[colors[int(k)] for k in s.tolist()], s=6, zorder=3)
        ax.set_title(f"{label} ({ep.n_episodes} episodes)")
        if notes and notes.get(label):
            ax.text(
                0.98,
                0.5,
                "\n".join(notes[label]),
                transform=ax.transAxes,
                ha="right",
                va="center",
                color="tab:red",
                fontsize=9,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "tab:red"},
            )
        ax.set_xlabel("step")
        ax.grid(alpha=0.2)
    axes[0][0].set_ylabel(f"learned reward ({formulation})")
    handles = [
        Patch(color=colors[k], label=f"stage {k}: before {name}")
        for k, name in enumerate(stage_names)
    ]
    handles.append(Patch(color=colors[n_stages], label=f"stage {n_stages}: success"))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 4), frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------- the report
@dataclass
class InspectionReport:
    """What :func:`inspect_artifact` measured (all per-head tensors are ``[K]``).

    Attributes:
        stage_names: the ``K`` stage names, success last (head ``k`` judges progress
            towards ``stage_names[k]``).
        trained: the artifact's ``trained`` mask.
        policy_counts / demo_counts: states at each head's stage.
        saturation_policy / saturation_demos: :func:`head_saturation` on the states at
            each head's stage (NaN where there is none; ``None`` without demos).
        logits_policy: ``[K, 2]`` min / max logit on the policy's states at each stage.
        rises_policy_within: ``[K]``, :func:`reward_rises` along the policy's episodes
            within each head's stage (does the head's term grow as the policy acts?).
        policy_reached: ``[K]``, the share of the policy's episodes that got past
            stage ``k`` (reached stage ``k + 1``; the last one is the success rate).
        rises_demos: :func:`reward_rises` along the demos (all steps).
        rises_within: ``[K]``, the same within each head's stage.
        separability: :func:`first_row_separability` of demo vs policy first states.
        separability_rows: how many of each it compared ``(demos, policy)``.
        warnings: the WARNING lines.
        table: the markdown written to ``inspect.md``.
        png, markdown: the files written.

    Examples:
        >>> report = inspect_artifact("outputs/learn/.../reward.pt", "pick_place_train")  # doctest: +SKIP
        >>> report = InspectionReport(  # the fields of a report, by hand
        ...     stage_names=["grasped", "success"], trained=torch.tensor([True, True]),
        ...     policy_counts=torch.tensor([95, 5]), saturation_policy=torch.tensor([0.97, 0.0]),
        ...     logits_policy=torch.tensor([[-8.0, -3.5], [0.2, 0.6]]))
        >>> [name for name, sat in zip(report.stage_names, report.saturation_policy.tolist())
        ...  if sat > SATURATION_WARNING]  # heads whose reward term is flat
        ['grasped']
        >>> report.warnings, report.png
        ([], None)
    """

    stage_names: list[str]
    trained: torch.Tensor
    policy_counts: torch.Tensor
    saturation_policy: torch.Tensor
    logits_policy: torch.Tensor
    rises_policy_within: torch.Tensor | None = None
    policy_reached: torch.Tensor | None = None
    demo_counts: torch.Tensor | None = None
    saturation_demos: torch.Tensor | None = None
    rises_demos: float | None = None
    rises_within: torch.Tensor | None = None
    separability: float | None = None
    separability_rows: tuple[int, int] | None = None
    warnings: list[str] = field(default_factory=list)
    table: str = ""
    png: Path | None = None
    markdown: Path | None = None


def _pct(x: float) -> str:
    return "-" if x is None or math.isnan(x) else f"{100 * x:.0f}%"


def _warnings(
    report: InspectionReport, n_stages: int, formulation: str, policy_name: str
) -> list[str]:
    out = []
    for k in range(n_stages):
        sat = float(report.saturation_policy[k])
        if math.isnan(sat) or sat <= SATURATION_WARNING:
            continue
        lo, hi = report.logits_policy[k].tolist()
        band = stage_band(k, n_stages, formulation)
        floor = f" (flat at {band[0]:.3f})" if formulation == "drs" and band else ""
        out.append(
            f"WARNING: head {k} (towards {report.stage_names[k]}): the reward term is at its "
            f"floor on {_pct(sat)} of the {policy_name} policy's states at stage {k} "
            f"({int(report.policy_counts[k])} states, logits {lo:.1f}..{hi:.1f}): the learned "
            f"reward gives no gradient there{floor}: at this stage the reward is a constant "
            f"and only reaching stage {k + 1} changes it."
        )
    if report.saturation_demos is not None:
        for k in range(n_stages):
            sat = float(report.saturation_demos[k])
            if not math.isnan(sat) and sat > SATURATION_WARNING:
                out.append(
                    f"WARNING: head {k} (towards {report.stage_names[k]}): the reward term is at "
                    f"its floor on {_pct(sat)} of the demos' states at stage {k}: the reward "
                    "scores the demonstrations themselves as failures there."
                )
    if report.separability is not None and report.separability > SATURATION_WARNING:
        out.append(
            f"WARNING: the demos' first states are separable from the {policy_name} policy's "
            f"(held-out accuracy {report.separability:.2f}): the demos carry a signature "
            "(e.g. saturated first commands) a head can learn instead of task progress."
        )
    return out


def _table(report: InspectionReport) -> str:
    n = len(report.stage_names)
    demos = report.saturation_demos is not None
    head = ["head", "towards", "trained", "policy states at k", "saturated (policy)", "logits"]
    policy_rises = report.rises_policy_within is not None
    if policy_rises:
        head += ["policy rising in stage k", "policy episodes past k"]
    if demos:
        head += ["demo states at k", "saturated (demos)", "demos rising in stage k"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k in range(n):
        lo, hi = report.logits_policy[k].tolist()
        row = [
            str(k),
            report.stage_names[k],
            "yes" if bool(report.trained[k]) else "no (term 0)",
            str(int(report.policy_counts[k])),
            _pct(float(report.saturation_policy[k])),
            "-" if math.isnan(lo) else f"{lo:.1f}..{hi:.1f}",
        ]
        if policy_rises:
            row += [
                _pct(float(report.rises_policy_within[k])),
                _pct(float(report.policy_reached[k])),
            ]
        if demos:
            row += [
                str(int(report.demo_counts[k])),
                _pct(float(report.saturation_demos[k])),
                _pct(float(report.rises_within[k])),
            ]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def compose_task_config(task: str, overrides: Sequence[str] = ()) -> Any:
    """The ``learn`` config with ``task=<task>`` and ``overrides`` (Hydra syntax), validated.

    Examples:
        >>> compose_task_config("point_pick_place_train").task.family
        'point_pick_place'
    """
    from hydra import compose, initialize_config_module

    from torchrl_drs.trainer import validate_config

    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose("learn", overrides=[f"task={task}", *overrides])
    validate_config(cfg)
    return cfg


def tasks_of_family(family: str) -> list[str]:
    """The task configs (``conf/task/*.yaml``) that declare ``family: <family>``.

    Examples:
        >>> tasks_of_family("point_pick_place")
        ['point_pick_place_test', 'point_pick_place_train']
    """
    from hydra import compose, initialize_config_module

    import torchrl_drs.conf

    folder = Path(next(iter(torchrl_drs.conf.__path__))) / "task"
    out = []
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        for name in sorted(p.stem for p in folder.glob("*.yaml")):
            task = compose("learn", overrides=[f"task={name}"]).task
            if task.get("family") == family:
                out.append(name)
    return out


def _check_family(meta: dict[str, Any], cfg: Any) -> None:
    saved, task_family = meta.get("task_family"), cfg.task.get("family")
    if saved is not None and task_family is not None and saved != task_family:
        tasks = tasks_of_family(saved)
        hint = f" ({', '.join(tasks)})" if tasks else ""
        raise RewardCompatibilityError(
            f"Task family mismatch: the reward was learned on task family {saved!r}, task "
            f"{cfg.task.name!r} belongs to {task_family!r}. Inspect it with a task of its "
            f"family{hint}."
        )


def inspect_artifact(
    reward: str | os.PathLike,
    task: str | None = None,
    *,
    cfg: Any = None,
    demos: str | os.PathLike | None = None,
    episodes: int = 16,
    policy: str = "random",
    out: str | os.PathLike | None = None,
    overrides: Sequence[str] = (),
    num_envs: int | None = None,
    first_states: int = 128,
    seed: int = 0,
    verbose: bool = True,
) -> InspectionReport:
    """Runs a reward artifact over demos and policy episodes; writes ``reward.png`` and ``inspect.md``.

    Args:
        reward: the ``reward.pt`` (from ``drs-learn`` or :func:`~torchrl_drs.save_reward`).
        task (str): a task config name (``conf/task/<task>.yaml``) of the artifact's family.
        cfg: instead of ``task``, a composed config (``learn``/``reuse`` layout).
        demos: a demo file (``.pt`` TensorDict, ManiSkill ``.h5``, reference ``.pkl``),
            as for ``drs-learn demos=``.
        episodes (int): policy episodes. Defaults to ``16``.
        policy (str): a key of :data:`POLICIES`, or a ``drs-learn`` / ``drs-reuse`` run
            directory: its trained agent's greedy actions (:func:`agent_policy`).
            Defaults to ``"random"``.
        out: the output folder. Defaults to ``inspect/`` next to the artifact.
        overrides: further Hydra overrides of the task config (e.g. ``task.env.max_steps=50``).
        num_envs (int, optional): envs side by side (default ``min(episodes, 16)``).
        first_states (int): with demos, how many policy first next-states
            :func:`~torchrl_drs.diagnostics.first_row_separability` compares with the
            demos' (the episodes' first states, then one-step rollouts from fresh
            resets for the rest). Defaults to ``128``.
        seed (int): env and policy seed. Defaults to ``0``.
        verbose (bool): print the table and the warnings. Defaults to ``True``.

    Raises:
        RewardCompatibilityError: the artifact does not fit the task (family,
            observation layout, number of stages, indicator names).

    Examples:
        >>> import tempfile
        >>> from torchrl_drs import save_reward
        >>> d = Path(tempfile.mkdtemp())
        >>> reward = save_reward(d / "reward.pt", StageDiscriminator(12, 3).mark_all_trained(),
        ...     indicator_names=["grasped", "placed"], task_family="point_pick_place")
        >>> report = inspect_artifact(reward, "point_pick_place_train", episodes=2, verbose=False)
        >>> report.stage_names, report.warnings  # a fresh reward: no head at its floor
        (['grasped', 'placed', 'success'], [])
        >>> sorted(p.name for p in (d / "inspect").iterdir())
        ['inspect.md', 'reward.png']
        >>> other = save_reward(d / "other.pt", StageDiscriminator(7, 3), task_family="point_pick_place")
        >>> inspect_artifact(other, "point_pick_place_train", episodes=2)
        Traceback (most recent call last):
        ...
        torchrl_drs.artifact.RewardCompatibilityError: Observation size mismatch for 'observation': the reward was trained on 7 features, the env gives 12. ...
    """
    from torchrl_drs.builders import load_demos, make_env

    reward = Path(reward)
    disc, meta = load_reward(reward)
    formulation = meta.get("formulation", "drs")
    if policy not in POLICIES and not Path(policy).is_dir():
        raise ValueError(
            f"policy: expected one of {sorted(POLICIES)} or a drs-learn / drs-reuse run "
            f"directory, got {policy!r} (no such directory). Fix: pass a policy name or the "
            "path of a run that saved a checkpoint."
        )
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}.")
    if cfg is None:
        if task is None:
            raise ValueError("inspect_artifact: pass task=<task config name> or cfg=.")
        extra = list(overrides)
        one_stage = meta["n_stages"] == 1 and meta.get("indicator_names") == []
        if one_stage and not any(o.startswith("reward=") for o in extra):
            extra.append("reward=one_stage")  # a one-stage artifact: the env without indicators
        cfg = compose_task_config(task, extra)
    _check_family(meta, cfg)
    if policy in POLICIES:
        make_policy, policy_name = POLICIES[policy], policy
    else:
        make_policy = agent_policy(policy, family=cfg.task.get("family"))
        policy_name = f"agent {Path(policy).name}"
    n_envs = num_envs or min(episodes, 16)
    env = make_env(cfg, n_envs, seed=seed)
    try:
        check_compatible(meta, env)
        horizon = int(cfg.task.get("horizon") or 100)
        torch.manual_seed(seed)
        act = make_policy(env)
        obs, stage, valid = rollout_episodes(env, act, episodes, horizon)
        demo_td = None
        if demos is not None:
            cfg.demos = str(demos)  # the trainer's own reader of cfg.demos
            demo_td = load_demos(cfg, meta["obs_dim"])
        agent_first = obs[:, 0]
        if demo_td is not None and first_states > episodes:
            more = rollout_episodes(env, act, first_states - episodes, horizon=1)[0][:, 0]
            agent_first = torch.cat([agent_first, more])
    finally:
        env.close()
    n_stages = disc.n_stages
    stage_names = [*(meta.get("indicator_names") or []), "success"]
    if len(stage_names) != n_stages:
        stage_names = [f"stage {k + 1}" for k in range(n_stages - 1)] + ["success"]
    agent = EpisodeRewards.from_padded(disc, obs, stage, valid, formulation)
    a_obs, a_stage = agent.states()
    counts = torch.arange(n_stages).unsqueeze(-1) == a_stage
    report = InspectionReport(
        stage_names=stage_names,
        trained=disc.trained.clone(),
        policy_counts=counts.sum(-1),
        saturation_policy=head_saturation(disc, a_obs, a_stage),
        logits_policy=head_logit_range(disc, a_obs, a_stage),
        rises_policy_within=torch.tensor(
            [reward_rises(agent.reward, agent.stage, at_stage=k) for k in range(n_stages)]
        ),
        # [E, K]: did episode e ever reach stage k + 1 (the stage after head k's)?
        policy_reached=(agent.stage.unsqueeze(-1) > torch.arange(n_stages)).any(1).float().mean(0),
    )
    panels = [(f"{policy_name} policy", agent)]
    if demo_td is not None:
        demo = EpisodeRewards.from_demos(disc, demo_td, formulation)
        d_obs, d_stage = demo.states()
        report.demo_counts = (torch.arange(n_stages).unsqueeze(-1) == d_stage).sum(-1)
        report.saturation_demos = head_saturation(disc, d_obs, d_stage)
        report.rises_demos = reward_rises(demo.reward)
        report.rises_within = torch.tensor(
            [reward_rises(demo.reward, demo.stage, at_stage=k) for k in range(n_stages)]
        )
        demo_first = first_rows(demo_td).float()
        report.separability_rows = (demo_first.shape[0], agent_first.shape[0])
        if min(report.separability_rows) >= 2:
            report.separability = first_row_separability(demo_first, agent_first, seed=seed)
        panels.insert(0, ("demos", demo))
    report.warnings = _warnings(report, n_stages, formulation, policy_name)

    out = Path(out) if out is not None else reward.parent / "inspect"
    out.mkdir(parents=True, exist_ok=True)
    title = f"{reward.parent.name}/{reward.name} on {cfg.task.name} (K={n_stages}, {formulation})"
    notes: dict[str, list[str]] = {}
    for label, sat in (
        (panels[-1][0], report.saturation_policy),
        ("demos", report.saturation_demos),
    ):
        if sat is not None:
            notes[label] = [
                f"head {k}: at its floor on {_pct(float(x))} of stage-{k} states"
                for k, x in enumerate(sat.tolist())
                if not math.isnan(x) and x > SATURATION_WARNING
            ]
    report.png = plot_rewards(
        out / "reward.png", panels, stage_names, formulation, title, notes=notes
    )
    lines = [
        f"# Learned reward: {reward}",
        "",
        f"Task {cfg.task.name} (family {cfg.task.get('family')}), K={n_stages}, formulation "
        f"{formulation}; {agent.n_episodes} {policy_name}-policy episodes"
        + (f", {demo.n_episodes} demo episodes ({demos})" if demo_td is not None else "")
        + ".",
        "",
        "Head k judges the states at stage k (its term of the reward); *saturated*: "
        "tanh(D_k) < -0.99, the reward at its band's floor, flat.",
        "",
        _table(report),
        "",
    ]
    if report.rises_demos is not None:
        lines.append(
            f"Reward rises along the demos: {_pct(report.rises_demos)} of {demo.n_episodes} "
            "episodes (Kendall's tau of reward with time > 0; the stage bands make a "
            "stage-reaching demo rise whatever the heads; the per-stage column judges the heads)."
        )
    if report.separability is not None:
        lines.append(
            f"First-state separability, demos vs {policy_name} policy: {report.separability:.2f} "
            f"over {report.separability_rows[0]} demo and {report.separability_rows[1]} policy "
            "first next-states (held-out balanced accuracy of a fresh head; 0.5: no demo signature, 1.0: one a "
            "head can learn instead of task progress)."
        )
    lines += ["", *report.warnings, "", f"![reward per step]({report.png.name})", ""]
    report.table = "\n".join(lines)
    report.markdown = out / "inspect.md"
    report.markdown.write_text(report.table)
    if verbose:
        print("\n".join(lines[:-3]))
        print(f"[drs-inspect] wrote {report.png} and {report.markdown}")
    return report
