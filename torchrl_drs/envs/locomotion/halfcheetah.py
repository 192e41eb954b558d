"""Gymnasium's MuJoCo HalfCheetah (``HalfCheetah-v5``) as a batched TorchRL env, with a damping variant.

The DrS locomotion transfer (paper appendix G.2): a one-stage task whose success
is an episode return above :data:`SUCCESS_RETURN` (4800, the ``reward_threshold``
Gymnasium registers for HalfCheetah). The reward is learned on the standard
cheetah (variant ``"train"``) and reused on one whose front-leg joints
(:data:`FRONT_LEG_JOINTS`: ``fthigh``, ``fshin``, ``ffoot``) have 1.5 times their
damping (variant ``"test"``), which makes running fast harder. The paper used
``HalfCheetah-v3`` (mujoco-py); this is ``v5`` (the ``mujoco`` bindings), whose
model file, observation and reward are those of ``v3`` with the default options.

Physics, observation and reward are Gymnasium's, step for step: the model is
Gymnasium's own ``half_cheetah.xml``, each env step is ``mj_step`` with
``nstep=5`` (``frame_skip``), the observation is ``qpos[1:]`` (8) and ``qvel`` (9),
the reward ``(x_after - x_before) / dt - 0.1 * |a|^2`` and a reset draws
``qpos0 + U(-0.1, 0.1)`` and ``0.1 * N(0, 1)`` velocities
(``tests/test_halfcheetah.py`` checks trajectories against ``gymnasium.make``,
bit for bit, across time-limit resets). Actions are clipped to ``[-1, 1]``
before use (Gymnasium leaves that to MuJoCo's ``ctrlrange`` and charges the
control cost on the unclipped action; the two agree inside the action spec).

Stepping: ``num_envs`` ``MjData`` of one ``MjModel`` are stepped in turn in this
process. A MuJoCo CPU step runs one ``MjData`` per call, so that loop is the
batch; ``mujoco.rollout`` batches in C but does not hand back the solver's
warm start, so its trajectories drift from Gymnasium's (``|obs|`` differences of
6e-6 after 100 steps, 0.5 after 500 on random actions) and it measured no faster.
Gymnasium's ``SyncVectorEnv`` and ``AsyncVectorEnv`` measured slower
(``benchmarks/bench_halfcheetah_env.py``).

Success is known at the episode's end. An episode always lasts ``max_steps``
(1000) steps (HalfCheetah has no failure termination); its last step has
``success = episode_return > success_return``. Every other step has
``success = False``. So:

- DrS's stage buffers route a successful episode, whole, to the success buffer
  (its highest stage, 1, is reached at its last step) and a failed one, whole,
  to the failure buffer (:class:`~torchrl_drs.buffers.StageBuffers`), as the
  paper's one-stage DrS does with episode success labels;
- a successful episode ends ``terminated`` (success terminates, as in every
  family), a failed one ``truncated`` by the time limit (bootstrapped through);
- ``reward_mode="sparse"`` pays 1 at that last step of a successful episode.

A success that fired the moment the running return crossed the threshold (and
ended the episode there) would also route right, but it would cut the dense
(human) reward's episodes short of Gymnasium's 1000 steps and make their
returns incomparable with the usual HalfCheetah numbers.

Keys (``B = (num_envs,)``):

- ``"observation"``: float32 ``[*B, 17]`` (:data:`OBS_DIM`), unbounded.
- ``"success"``: bool ``[*B]`` (see above); ``"episode_return"``: float32 ``[*B]``,
  the env's own (human) reward summed since the episode's reset, whatever the
  ``reward_mode`` (what ``success`` reads; 0 at reset).
- ``"action"``: :class:`~torchrl.data.Bounded` ``[-1, 1]``, float32 ``[*B, 6]``.
- ``"reward"``: float32 ``[*B, 1]``: ``"sparse"``: success as 0/1; ``"dense"``
  (= ``"normalized_dense"``: there is no normalised form) the env's own reward.
- ``"terminated"``, ``"truncated"``, ``"done"``: bool ``[*B, 1]``.

The ``("next", ...)`` entries of a done step are the episode's real final
state; torchrl then resets the done envs through the ``"_reset"`` mask (its
collectors and ``rollout`` do), so the next root entries are the reset state.

Examples:
    >>> env = HalfCheetahEnv(num_envs=2, variant="test", seed=0)
    >>> td = env.rollout(3)
    >>> td["next", "observation"].shape, td["next", "episode_return"].shape
    (torch.Size([2, 3, 17]), torch.Size([2, 3]))
    >>> FAMILY.n_stages, FAMILY.horizon
    (1, 1000)
"""

from __future__ import annotations

import copy
import functools
import os
import re
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_drs.envs.family import TaskFamily, register_family

__all__ = [
    "CTRL_COST_WEIGHT",
    "FAMILY",
    "FRAME_SKIP",
    "FRONT_LEG_JOINTS",
    "OBS_DIM",
    "REWARD_MODES",
    "RESET_NOISE_SCALE",
    "SUCCESS_RETURN",
    "VARIANTS",
    "HalfCheetahEnv",
    "make_demos",
    "model_path",
]

#: Success: an episode return above this (Gymnasium's ``reward_threshold`` of HalfCheetah).
SUCCESS_RETURN: float = 4800.0
#: The joints whose damping the test variant scales (the front thigh, shin and foot).
FRONT_LEG_JOINTS: tuple[str, ...] = ("fthigh", "fshin", "ffoot")
#: Damping factor of :data:`FRONT_LEG_JOINTS` per variant.
VARIANTS: dict[str, float] = {"train": 1.0, "test": 1.5}
#: Gymnasium's HalfCheetah-v5 defaults: physics steps per env step, control cost, reset noise.
FRAME_SKIP: int = 5
CTRL_COST_WEIGHT: float = 0.1
FORWARD_REWARD_WEIGHT: float = 1.0
RESET_NOISE_SCALE: float = 0.1
#: Observation size: ``qpos`` without the x position (8) and ``qvel`` (9).
OBS_DIM: int = 17
#: Accepted ``reward_mode`` values (``"dense"`` and ``"normalized_dense"`` are the same).
REWARD_MODES: tuple[str, ...] = ("sparse", "dense", "normalized_dense")


def model_path() -> Path:
    """Gymnasium's ``half_cheetah.xml`` (the model of ``HalfCheetah-v5``).

    Examples:
        >>> model_path().name
        'half_cheetah.xml'
    """
    import gymnasium.envs.mujoco as gym_mujoco

    return Path(gym_mujoco.__file__).parent / "assets" / "half_cheetah.xml"


@functools.lru_cache(maxsize=1)
def _base_model() -> mujoco.MjModel:
    """Gymnasium's model, compiled once per process.

    The file's ``<compiler settotalmass="14">`` is deprecated in MuJoCo 3+: compiling
    it prints a warning and writes ``MUJOCO_LOG.TXT`` into the working directory
    (every run directory). So the attribute is taken out and applied as MuJoCo's
    warning says, ``mj_setTotalmass`` then ``mj_setConst`` on the compiled model,
    which gives the same masses, inertias and derived constants, bit for bit
    (``tests/test_halfcheetah.py`` compares them and the trajectories with
    ``gym.make``'s).
    """
    xml = model_path().read_text()
    total = re.search(r'\ssettotalmass="([^"]+)"', xml)
    if total is None:
        return mujoco.MjModel.from_xml_path(str(model_path()))
    model = mujoco.MjModel.from_xml_string(xml.replace(total.group(0), ""))
    mujoco.mj_setTotalmass(model, float(total.group(1)))
    mujoco.mj_setConst(model, mujoco.MjData(model))
    return model


def _build_model(front_damping_scale: float) -> mujoco.MjModel:
    model = copy.copy(_base_model())
    for name in FRONT_LEG_JOINTS:
        dof = model.jnt_dofadr[model.joint(name).id]
        model.dof_damping[dof] *= front_damping_scale
    return model


class HalfCheetahEnv(EnvBase):
    """A batch of Gymnasium HalfCheetah-v5 cheetahs (one stage: success = episode return > 4800).

    Physics, keys, specs, success and terminal semantics: see the module docstring
    (:mod:`torchrl_drs.envs.locomotion.halfcheetah`). Partial resets follow the
    torchrl protocol (an ``"_reset"`` mask resets the masked envs only).

    Args:
        num_envs (int): cheetahs stepped together. Defaults to ``16``.
        variant (str): ``"train"`` (the standard model) or ``"test"`` (front-leg
            damping x1.5), see :data:`VARIANTS`. Defaults to ``"train"``.
        max_steps (int): the time limit (episode length). Defaults to ``1000``.
        success_return (float): the episode return above which an episode
            succeeds. Defaults to :data:`SUCCESS_RETURN`.
        front_damping_scale (float, optional): overrides the variant's damping factor
            of :data:`FRONT_LEG_JOINTS`.
        device (torch.device, optional): where the outputs go. Defaults to the CPU.
        seed (int, optional): seed of the reset noise (a :class:`numpy.random.Generator`;
            also :meth:`set_seed`). ``None``: drawn from torch's global generator.
        reward_mode (str): one of :data:`REWARD_MODES`. Defaults to ``"sparse"``.

    Examples:
        >>> import torch
        >>> env = HalfCheetahEnv(num_envs=2, max_steps=4, success_return=-1e9, seed=0)
        >>> td = env.rollout(4)
        >>> td["next", "success"].tolist()  # known at the episode's end
        [[False, False, False, True], [False, False, False, True]]
        >>> td["next", "terminated"].squeeze(-1)[:, -1].tolist()
        [True, True]
        >>> test = HalfCheetahEnv(num_envs=1, variant="test")
        >>> float(test.damping("fthigh") / env.damping("fthigh"))
        1.5
    """

    def __init__(
        self,
        num_envs: int = 16,
        variant: str = "train",
        max_steps: int = 1000,
        success_return: float = SUCCESS_RETURN,
        front_damping_scale: float | None = None,
        device: torch.device | str | None = None,
        seed: int | None = None,
        reward_mode: str = "sparse",
    ) -> None:
        if variant not in VARIANTS:
            raise ValueError(
                f"HalfCheetahEnv: variant must be one of {list(VARIANTS)}, got {variant!r}."
            )
        if reward_mode not in REWARD_MODES:
            raise ValueError(
                f"HalfCheetahEnv: reward_mode must be one of {list(REWARD_MODES)}, got "
                f"{reward_mode!r}."
            )
        if num_envs < 1:
            raise ValueError(f"HalfCheetahEnv: num_envs must be >= 1, got {num_envs}.")
        if max_steps < 1:
            raise ValueError(f"HalfCheetahEnv: max_steps must be >= 1, got {max_steps}.")
        scale = VARIANTS[variant] if front_damping_scale is None else float(front_damping_scale)
        if not scale > 0:
            raise ValueError(f"HalfCheetahEnv: front_damping_scale must be > 0, got {scale}.")
        device = torch.device("cpu" if device is None else device)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs = num_envs
        self.variant = variant
        self.max_steps = int(max_steps)
        self.success_return = float(success_return)
        self.front_damping_scale = scale
        self.reward_mode = reward_mode
        self._dense = reward_mode != "sparse"

        self.mj_model = _build_model(scale)
        self._data = [mujoco.MjData(self.mj_model) for _ in range(num_envs)]
        self.dt = float(self.mj_model.opt.timestep) * FRAME_SKIP
        nq, nv = self.mj_model.nq, self.mj_model.nv
        self._init_qpos = self._data[0].qpos.copy()  # Gymnasium's init_qpos (the model's qpos0)
        self._init_qvel = self._data[0].qvel.copy()
        # the batch's state, gathered after every step and reset (float64, as MuJoCo's)
        self._qpos = np.tile(self._init_qpos, (num_envs, 1))
        self._qvel = np.zeros((num_envs, nv))
        self._t = np.zeros(num_envs, dtype=np.int64)
        self._return = np.zeros(num_envs)
        if nq - 1 + nv != OBS_DIM:  # a Gymnasium model file of another layout
            raise ValueError(
                f"HalfCheetahEnv: {model_path()} has nq={nq}, nv={nv}: observations of "
                f"{nq - 1 + nv} values, expected {OBS_DIM}. This env reads HalfCheetah-v5's model."
            )

        b = (num_envs,)
        flag = Categorical(2, shape=b, dtype=torch.bool, device=device)
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*b, OBS_DIM), dtype=torch.float32, device=device),
            success=flag,
            episode_return=Unbounded(shape=b, dtype=torch.float32, device=device),
            shape=b,
            device=device,
        )
        self.action_spec = Bounded(
            -1.0, 1.0, shape=(*b, self.mj_model.nu), dtype=torch.float32, device=device
        )
        self.reward_spec = Unbounded(shape=(*b, 1), dtype=torch.float32, device=device)
        done = Categorical(2, shape=(*b, 1), dtype=torch.bool, device=device)
        self.done_spec = Composite(
            done=done, terminated=done.clone(), truncated=done.clone(), shape=b, device=device
        )
        self._rng = np.random.default_rng(0)
        self._set_seed(seed)

    # ------------------------------------------------------------------- state
    @property
    def qpos(self) -> np.ndarray:
        """The cheetahs' joint positions (x position first), float64 ``[num_envs, 9]`` (a copy)."""
        return self._qpos.copy()

    @property
    def qvel(self) -> np.ndarray:
        """The cheetahs' joint velocities, float64 ``[num_envs, 9]`` (a copy)."""
        return self._qvel.copy()

    @property
    def elapsed_steps(self) -> np.ndarray:
        """Steps taken in each env's current episode, int64 ``[num_envs]`` (a copy)."""
        return self._t.copy()

    def damping(self, joint: str) -> float:
        """The damping of ``joint`` (a joint name of the model) in this env's model.

        Examples:
            >>> HalfCheetahEnv(1).damping("ffoot")
            1.5
        """
        return float(
            self.mj_model.dof_damping[self.mj_model.jnt_dofadr[self.mj_model.joint(joint).id]]
        )

    # -------------------------------------------------------------- EnvBase API
    def _gather(self, index: np.ndarray | range) -> None:
        for i in index:
            self._qpos[i] = self._data[i].qpos
            self._qvel[i] = self._data[i].qvel

    def _output(self, success: np.ndarray) -> dict[str, torch.Tensor]:
        obs = np.concatenate([self._qpos[:, 1:], self._qvel], axis=1)
        out = {
            "observation": torch.from_numpy(obs.astype(np.float32)),
            "success": torch.from_numpy(success),
            "episode_return": torch.from_numpy(self._return.astype(np.float32)),
        }
        return {k: v.to(self.device) for k, v in out.items()}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        index: np.ndarray | range = range(self.num_envs)
        if tensordict is not None:
            reset = tensordict.get("_reset", None)
            if reset is not None:
                mask = reset.reshape(self.num_envs).to("cpu", torch.bool).numpy()
                index = np.flatnonzero(mask)
        model, noise = self.mj_model, RESET_NOISE_SCALE
        for i in index:  # Gymnasium's MujocoEnv.reset + HalfCheetahEnv.reset_model
            data = self._data[i]
            mujoco.mj_resetData(model, data)
            data.qpos[:] = self._init_qpos + self._rng.uniform(-noise, noise, size=model.nq)
            data.qvel[:] = self._init_qvel + noise * self._rng.standard_normal(model.nv)
            mujoco.mj_forward(model, data)
        self._gather(index)
        self._t[index] = 0
        self._return[index] = 0.0
        out = self._output(np.zeros(self.num_envs, dtype=bool))
        not_done = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        out.update(done=not_done, terminated=not_done.clone(), truncated=not_done.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(self.num_envs, -1)
        # float32, as the action spec and Gymnasium's Box: the control cost is computed
        # in it, as Gymnasium does on a float32 action
        action = action.detach().to("cpu", torch.float32).clamp(-1.0, 1.0).numpy()
        x_before = self._qpos[:, 0].copy()
        model = self.mj_model
        for i, data in enumerate(self._data):  # one MjData per MuJoCo call (module docstring)
            data.ctrl[:] = action[i]
            mujoco.mj_step(model, data, nstep=FRAME_SKIP)
        self._gather(range(self.num_envs))
        x_velocity = (self._qpos[:, 0] - x_before) / self.dt
        # summed in float32, weighted in float64: Gymnasium's `weight * np.sum(np.square(a))`
        ctrl_cost = CTRL_COST_WEIGHT * np.square(action).sum(1).astype(np.float64)
        reward = FORWARD_REWARD_WEIGHT * x_velocity - ctrl_cost
        self._return += reward
        self._t += 1
        at_limit = self._t >= self.max_steps
        success = at_limit & (self._return > self.success_return)
        out = self._output(success)
        terminated = out["success"].unsqueeze(-1)
        truncated = torch.from_numpy(at_limit & ~success).unsqueeze(-1).to(self.device)
        paid = reward if self._dense else success.astype(np.float64)
        out["reward"] = torch.from_numpy(paid.astype(np.float32)).unsqueeze(-1).to(self.device)
        out.update(terminated=terminated, truncated=truncated, done=terminated | truncated)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:  # a fresh, non-reproducible seed from torch's global generator
            seed = int(torch.empty((), dtype=torch.int64).random_())
        self._rng = np.random.default_rng(int(seed) % 2**63)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_envs={self.num_envs}, variant={self.variant!r}, "
            f"front_damping_scale={self.front_damping_scale}, max_steps={self.max_steps}, "
            f"success_return={self.success_return}, reward_mode={self.reward_mode!r})"
        )


def make_demos(
    policy: Any,
    num_episodes: int,
    variant: str = "train",
    seed: int = 0,
    num_envs: int = 16,
    **env_kwargs: Any,
) -> TensorDict:
    """Successful episodes (return > ``success_return``) of ``policy``, in the trainer's layout.

    Rolls ``policy`` greedily (its deterministic action) on ``num_envs`` cheetahs
    with the family's stage transform appended and keeps the episodes that
    succeed (:func:`~torchrl_drs.demos.rollout_demos`) until ``num_episodes``. The
    result, saved as ``torch.save(td.to_dict(), path)``, is what
    ``drs-learn demos=<path>`` reads. HalfCheetah has no scripted demonstrator:
    the policy is a trained agent's (``load_agent(run_dir)[0].policy``,
    :func:`~torchrl_drs.agents.load_agent`), as the paper's demos came from trained
    RL agents.

    Args:
        policy: a TensorDict policy reading ``"observation"`` and writing ``"action"``.
        num_episodes (int): successful episodes to return.
        variant (str): the env variant. Defaults to ``"train"``.
        seed (int): env seed. Defaults to ``0``.
        num_envs (int): cheetahs rolled together. Defaults to ``16``.
        **env_kwargs: further :class:`HalfCheetahEnv` options (e.g. ``max_steps``).

    Examples:
        >>> from torchrl.envs.utils import RandomPolicy
        >>> env_kwargs = dict(max_steps=10, success_return=-5.0)  # a low bar, for the example
        >>> policy = RandomPolicy(HalfCheetahEnv(8).full_action_spec)  # uniform random actions
        >>> demos = make_demos(policy, 2, num_envs=8, **env_kwargs)
        >>> demos["episode"].unique().tolist(), demos["next", "observation"].shape[-1]
        ([0, 1], 17)
    """
    from torchrl.envs import TransformedEnv
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_drs.demos import rollout_demos
    from torchrl_drs.stages import StageIndicatorTransform

    base = HalfCheetahEnv(num_envs, variant=variant, seed=seed, **env_kwargs)
    env = TransformedEnv(base, StageIndicatorTransform({}, success_key=FAMILY.success_key))
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        return rollout_demos(env, policy, num_episodes, base.max_steps)


def _write_agent_demos(
    policy: Any,
    num: int,
    out: str | os.PathLike,
    *,
    seed: int = 0,
    max_attempts: int | None = None,
    verbose: bool = True,
    **env_kwargs: Any,
) -> dict[str, float]:
    """:func:`make_demos` of a trained agent saved as a ``.pt`` of ``td.to_dict()`` (``drs-demos --agent``)."""
    del max_attempts  # rollout_demos bounds its own rollouts
    start = time.perf_counter()
    demos = make_demos(policy, num, seed=seed, **env_kwargs)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(demos.to_dict(), out)
    if verbose:
        print(f"[demos] {num} agent demos ({demos.numel()} transitions) -> {out}")
    return {
        "demos": float(num),
        "seconds": time.perf_counter() - start,
        "steps_per_demo": demos.numel() / num,
    }


#: The family, declared once (see :class:`~torchrl_drs.envs.family.TaskFamily`).
FAMILY = register_family(
    TaskFamily(
        name="halfcheetah",
        indicators={},
        success_key="success",
        horizon=1000,
        env_target="torchrl_drs.envs.locomotion.halfcheetah.HalfCheetahEnv",
        split_option="variant",
        splits={"train": "train", "test": "test"},
        demo_count=100,
        agent_demo_writer=_write_agent_demos,
        description="Gymnasium MuJoCo HalfCheetah-v5: success = episode return > 4800; "
        "test: front-leg damping x1.5",
    )
)
