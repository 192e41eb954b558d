"""2D point pick-and-place (a CPU-sized stand-in for ManiSkill's PickCube) as a batched TorchRL env.

A point gripper moves in the arena ``[-1, 1]^2``. It must pick up a point object
(close the gripper within the grasp radius of it), carry it to a goal and come
to rest there. It is a three-stage task in the sense of DrS (docs/method.md §1,
§7, "pick-and-place"): the designed indicators are ``is_grasped`` and
``is_placed`` (object within :data:`PLACE_THRESHOLD` of the goal), the last
stage is ``success`` (placed and the gripper nearly still).

Dynamics of one step, with the action ``a`` in ``[-1, 1]^3`` (clipped to it):

1. The grip command is *closed* when ``a[2] > 0``. Opening releases a grasped
   object (it stays where it is).
2. The gripper's velocity (its displacement per step) becomes
   ``v = inertia * v + (1 - inertia) * step_size * c * a[:2]``, where the carry
   factor ``c = 1 / object_mass`` while an object is held and ``1`` otherwise.
   The gripper moves by ``v`` and is clamped to the arena; ``v`` is then the
   displacement actually made (a wall stops it).
3. A grasp happens on a *closing* step (open before, closed now) if the gripper,
   after its move, is within ``grasp_radius`` of the object; the object is then
   held at the gripper's centre and moves with it. Closing away from the object,
   or moving onto it while already closed, grasps nothing: the gripper must
   open and close again.

Indicators (bool ``[N]``, at every step and every reset): ``is_grasped``;
``is_placed`` = ``|goal - object| <= place_threshold`` (held or not);
``success`` = placed and ``|v| < still_speed`` (the gripper moved less than 0.01
in the step). Success terminates the episode; ``truncated`` is set after
``max_steps`` steps without success.

Starts: object, goal and gripper are drawn uniformly in the arena, conditioned on
``|goal - object| >= 0.3`` and ``|gripper - object| >= 0.1`` (so that nothing is
grasped, placed or solved at reset), in every variant alike.

Observation (float32, :data:`OBS_DIM` = 10 values; relative vectors as in
ManiSkill's ``tcp_to_obj_pos`` / ``obj_to_goal_pos``, no absolute object or goal
coordinates):

=====  ==================  ==========  ============================================
index  name                range       meaning
=====  ==================  ==========  ============================================
0, 1   ``gripper_xy``      [-1, 1]     gripper position
2, 3   ``gripper_to_obj``  [-2, 2]     ``object - gripper``
4, 5   ``obj_to_goal``     [-2, 2]     ``goal - object``
6, 7   ``velocity``        [-1, 1]     last displacement of the gripper / ``step_size``
8      ``closed``          {0, 1}      grip command state (1 = closed)
9      ``grasped``         {0, 1}      the object is held (as ManiSkill's ``is_grasped`` obs)
=====  ==================  ==========  ============================================

:class:`~torchrl_drs.stages.StageIndicatorTransform` with
``{"grasped": "is_grasped", "placed": "is_placed"}`` appends two more columns
(12 values). The variant's physical parameters (grasp radius, mass, inertia) are
deliberately *not* observed: a learned reward trained on one variant would see
them as constant inputs and would have to extrapolate on a new value (the
failure mode of the prototype's absolute goal coordinates, docs/findings.md §2); the
policy can read their effects from the velocity and the ``grasped`` flag.

Variants (:data:`VARIANTS`) differ only in physical parameters, never in the
ranges of positions:

=========  ================  ===============  ===========
variant    ``grasp_radius``  ``object_mass``  ``inertia``
=========  ================  ===============  ===========
``train``  0.06              1.0              0.0
``test``   0.04              1.5              0.3
=========  ================  ===============  ===========

The test variant needs a more precise approach, carries at 2/3 of the speed and
has momentum (the gripper overshoots unless it brakes), yet is solvable within
100 steps.

Measured (CPU, ``OMP_NUM_THREADS=1``, 20,000 episodes of up to 100 steps per variant,
seed 0):

- uniform random actions: grasped in 2.3 % (train) / 1.3 % (test) of the episodes,
  placed in 0 / 0 episodes, success in 0 / 0;
- :func:`scripted_action`: success in 100.0 % (train, 20000 / 20000) / 99.99 %
  (test, 19998 / 20000) of the episodes, in 41 / 52 steps on average.

Everything is a tensor of shape ``[num_envs, ...]`` on the env's device; one step
is a few dozen vectorised torch ops, with no Python loop over envs (measured
``env.step`` throughput: ``benchmarks/README.md``).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from torchrl_drs.envs.family import TaskFamily, register_family
from torchrl_drs.envs.toy._torch_env import BatchedTorchEnv

__all__ = [
    "FAMILY",
    "ARENA",
    "DENSE_DISTANCE_SCALE",
    "OBS_DIM",
    "OBS_LAYOUT",
    "PLACE_THRESHOLD",
    "REWARD_MODES",
    "STEP_SIZE",
    "STILL_SPEED",
    "VARIANTS",
    "PointPickPlaceEnv",
    "make_demos",
    "scripted_action",
]

#: Half-width of the square arena ``[-ARENA, ARENA]^2``.
ARENA: float = 1.0
#: Largest displacement per step and action component (times the carry factor).
STEP_SIZE: float = 0.05
#: ``is_placed``: the object is within this distance of the goal.
PLACE_THRESHOLD: float = 0.05
#: ``success`` needs a gripper displacement below this (per step).
STILL_SPEED: float = 0.01
#: Size of the observation vector (before the stage indicators are appended).
OBS_DIM: int = 10
#: Name and slice of each observation field (see the module docstring).
OBS_LAYOUT: dict[str, slice] = {
    "gripper_xy": slice(0, 2),
    "gripper_to_obj": slice(2, 4),
    "obj_to_goal": slice(4, 6),
    "velocity": slice(6, 8),
    "closed": slice(8, 9),
    "grasped": slice(9, 10),
}
#: Physical parameters of the named variants: ``"train"`` for learning, ``"test"`` for reuse.
VARIANTS: dict[str, dict[str, float]] = {
    "train": {"grasp_radius": 0.06, "object_mass": 1.0, "inertia": 0.0},
    "test": {"grasp_radius": 0.04, "object_mass": 1.5, "inertia": 0.3},
}
#: Accepted ``reward_mode`` values (``"dense"`` and ``"normalized_dense"`` are the same).
REWARD_MODES: tuple[str, ...] = ("sparse", "dense", "normalized_dense")
#: Scale of the distances in the dense reward's ``1 - tanh(scale * d)`` terms.
DENSE_DISTANCE_SCALE: float = 2.0

# Minimum start distances (see the module docstring) and the number of candidate
# draws per reset; when every candidate is too close, a fixed fallback is used.
_MIN_GOAL_DIST = 0.3
_MIN_GRIPPER_DIST = 0.1
_CANDIDATES = 4
# Velocity feedback of scripted_action (stable for inertia 0 .. 0.3 and any carry factor).
_BRAKE = 0.2


def _obs_bounds() -> tuple[torch.Tensor, torch.Tensor]:
    """Per-column ``(low, high)`` of the observation (see :data:`OBS_LAYOUT`)."""
    a = ARENA
    high = torch.tensor([a, a, 2 * a, 2 * a, 2 * a, 2 * a, 1.0, 1.0, 1.0, 1.0])
    low = -high
    low[8:] = 0.0
    return low, high


def scripted_action(
    obs: torch.Tensor, step_size: float = STEP_SIZE, close_within: float = 0.02
) -> torch.Tensor:
    """A batched scripted policy that reads only the observation.

    Open, go to the object, close on it, carry it to the goal and stop there; a
    proportional controller on the relative vectors, with a velocity term that
    brakes under inertia. If a grasp fails, the next step opens the gripper again.
    It needs no variant parameter (it closes when the object is nearer than
    ``close_within``, which is below every variant's grasp radius).

    Args:
        obs (torch.Tensor): observations ``[..., D]`` with ``D >= OBS_DIM``; only the
            first :data:`OBS_DIM` columns are read, so the output of
            :class:`~torchrl_drs.stages.StageIndicatorTransform` works too.
        step_size (float): the env's ``step_size``. Defaults to :data:`STEP_SIZE`.
        close_within (float): distance to the object under which the gripper closes.

    Returns:
        Actions ``[..., 3]`` in ``[-1, 1]``, dtype and device of ``obs``.

    Examples:
        >>> import torch
        >>> env = PointPickPlaceEnv(num_envs=8, variant="test", seed=0)
        >>> td = env.reset()
        >>> for _ in range(100):
        ...     td["action"] = scripted_action(td["observation"])
        ...     td = env.step(td)["next"]
        ...     solved = td["success"] if _ == 0 else solved | td["success"]
        >>> bool(solved.all())
        True
    """
    if obs.shape[-1] < OBS_DIM:
        raise ValueError(
            f"scripted_action: observations need at least {OBS_DIM} columns, got "
            f"shape {tuple(obs.shape)}."
        )
    g2o = obs[..., 2:4]
    o2g = obs[..., 4:6]
    vel = obs[..., 6:8] * step_size
    closed = obs[..., 8] > 0.5
    grasped = obs[..., 9] > 0.5
    target = torch.where(grasped.unsqueeze(-1), o2g, g2o)
    move = ((target - _BRAKE * vel) / step_size).clamp(-1.0, 1.0)
    near = torch.linalg.vector_norm(g2o, dim=-1) < close_within
    grip = grasped | (near & ~closed)
    grip_cmd = torch.where(grip, 1.0, -1.0).to(obs.dtype).unsqueeze(-1)
    return torch.cat([move, grip_cmd], -1)


class PointPickPlaceEnv(BatchedTorchEnv):
    """Batched 2D point pick-and-place (three stages: grasped, placed, success), in pure torch.

    ``num_envs`` independent episodes are stepped at once. Dynamics, start
    distribution, observation layout and variants are described in the module
    docstring (:mod:`torchrl_drs.envs.toy.point_pick_place`).

    Keys and specs (``B = (num_envs,)``):

    - ``"observation"``: float32 ``[*B, 10]``, :class:`~torchrl.data.Bounded` per
      column (:data:`OBS_LAYOUT`).
    - ``"is_grasped"``, ``"is_placed"``, ``"success"``: bool ``[*B]`` (no trailing 1,
      as :class:`~torchrl_drs.stages.StageIndicatorTransform` reads them), at every
      step and reset (all ``False`` at reset).
    - ``"action"``: :class:`~torchrl.data.Bounded` ``[-1, 1]``, float32 ``[*B, 3]``:
      ``dx, dy`` (times ``step_size``) and the grip command (``> 0`` = close).
    - ``"reward"``: float32 ``[*B, 1]``. ``"sparse"``: ``success`` as 0/1.
      ``"dense"`` (= ``"normalized_dense"``): ManiSkill PickCube's dense reward
      divided by its maximum 5, so in ``[0, 1]``:
      ``reach + grasped + grasped * place + placed * static``, or ``5`` at success,
      with ``reach = 1 - tanh(2 |object - gripper|)``,
      ``place = 1 - tanh(2 |goal - object|)`` and
      ``static = 1 - tanh(5 |v| / step_size)`` (ManiSkill uses ``tanh(5 d)`` over a
      workspace of ~0.3 m; the arena here spans 2 units, hence
      :data:`DENSE_DISTANCE_SCALE` = 2).
    - ``"terminated"`` = success, ``"truncated"`` = time limit reached without
      success, ``"done"`` = either; bool ``[*B, 1]``.

    Partial resets follow the torchrl protocol: an ``"_reset"`` mask (``[*B]`` or
    ``[*B, 1]``) passed to :meth:`reset` resamples the masked envs only.

    Args:
        num_envs (int): number of parallel episodes. Defaults to ``16``.
        variant (str, optional): ``"train"`` or ``"test"`` (:data:`VARIANTS`): the
            defaults of ``grasp_radius``, ``object_mass`` and ``inertia``. Defaults
            to ``"train"``.
        max_steps (int): time limit in steps. Defaults to ``100``.
        device (torch.device, optional): device of every tensor. Defaults to the CPU.
        seed (int, optional): seed of the env's private :class:`torch.Generator`
            (also settable with :meth:`set_seed`). If ``None``, drawn from torch's
            global generator.
        reward_mode (str): one of :data:`REWARD_MODES`. Defaults to ``"sparse"``.
        grasp_radius (float, optional): overrides the variant's grasp radius.
        object_mass (float, optional): overrides the variant's mass (``>= 1``; the
            gripper moves ``1 / object_mass`` as fast while it holds the object).
        inertia (float, optional): overrides the variant's inertia, in ``[0, 1)``
            (the fraction of the last velocity kept in a step).
        step_size (float): displacement per unit action. Defaults to :data:`STEP_SIZE`.
        place_threshold (float): see ``is_placed``. Defaults to :data:`PLACE_THRESHOLD`.
        still_speed (float): see ``success``. Defaults to :data:`STILL_SPEED`.

    Attributes:
        variant (str or None): the variant name if the parameters are those of one
            of :data:`VARIANTS`, else ``None``.
        params (dict[str, float]): ``grasp_radius``, ``object_mass``, ``inertia``.

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = PointPickPlaceEnv(num_envs=4, variant="test", seed=0)
        >>> check_env_specs(env)
        >>> env.params
        {'grasp_radius': 0.04, 'object_mass': 1.5, 'inertia': 0.3}
        >>> td = env.reset()
        >>> td["observation"].shape, td["is_grasped"].shape, bool(td["success"].any())
        (torch.Size([4, 10]), torch.Size([4]), False)
        >>> td["action"] = torch.tensor([[1.0, 0.0, -1.0]]).expand(4, 3)
        >>> out = env.step(td)["next"]
        >>> out["reward"].shape, out["done"].shape
        (torch.Size([4, 1]), torch.Size([4, 1]))
        >>> env.rollout(250, break_when_any_done=False).shape  # auto-resets
        torch.Size([4, 250])

        With the stage indicators appended (the layout the trainer and demos use):

        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_drs.stages import StageIndicatorTransform
        >>> tenv = TransformedEnv(
        ...     env, StageIndicatorTransform({"grasped": "is_grasped", "placed": "is_placed"})
        ... )
        >>> tenv.reset()["observation"].shape
        torch.Size([4, 12])
    """

    def __init__(
        self,
        num_envs: int = 16,
        variant: str | None = None,
        max_steps: int = 100,
        device: torch.device | str | None = None,
        seed: int | None = None,
        reward_mode: str = "sparse",
        grasp_radius: float | None = None,
        object_mass: float | None = None,
        inertia: float | None = None,
        step_size: float = STEP_SIZE,
        place_threshold: float = PLACE_THRESHOLD,
        still_speed: float = STILL_SPEED,
    ) -> None:
        name = "train" if variant is None else variant
        if name not in VARIANTS:
            raise ValueError(
                f"PointPickPlaceEnv: unknown variant {variant!r}; known: {sorted(VARIANTS)}."
            )
        if reward_mode not in REWARD_MODES:
            raise ValueError(
                f"PointPickPlaceEnv: reward_mode must be one of {list(REWARD_MODES)}, "
                f"got {reward_mode!r}."
            )
        overrides = {"grasp_radius": grasp_radius, "object_mass": object_mass, "inertia": inertia}
        params = {
            k: float(v if overrides[k] is None else overrides[k]) for k, v in VARIANTS[name].items()
        }
        if num_envs < 1:
            raise ValueError(f"PointPickPlaceEnv: num_envs must be >= 1, got {num_envs}.")
        if max_steps < 1:
            raise ValueError(f"PointPickPlaceEnv: max_steps must be >= 1, got {max_steps}.")
        if not params["grasp_radius"] > 0:
            raise ValueError(f"PointPickPlaceEnv: grasp_radius must be > 0, got {params}.")
        if not params["object_mass"] >= 1.0:
            raise ValueError(
                f"PointPickPlaceEnv: object_mass must be >= 1 (a speed factor <= 1), got {params}."
            )
        if not 0.0 <= params["inertia"] < 1.0:
            raise ValueError(f"PointPickPlaceEnv: inertia must be in [0, 1), got {params}.")
        for key, v in (
            ("step_size", step_size),
            ("place_threshold", place_threshold),
            ("still_speed", still_speed),
        ):
            if not v > 0:
                raise ValueError(f"PointPickPlaceEnv: {key} must be > 0, got {v}.")
        device = torch.device("cpu" if device is None else device)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs = num_envs
        self.max_steps = int(max_steps)
        self.reward_mode = reward_mode
        self.params: dict[str, float] = params
        self.variant: str | None = next((k for k, v in VARIANTS.items() if v == params), None)
        self.grasp_radius = params["grasp_radius"]
        self.object_mass = params["object_mass"]
        self.inertia = params["inertia"]
        self.step_size = float(step_size)
        self.place_threshold = float(place_threshold)
        self.still_speed = float(still_speed)
        self._dense = reward_mode != "sparse"

        b = (num_envs,)
        low, high = _obs_bounds()
        self.observation_spec = Composite(
            observation=Bounded(
                low.expand(*b, OBS_DIM).to(device),
                high.expand(*b, OBS_DIM).to(device),
                shape=(*b, OBS_DIM),
                dtype=torch.float32,
                device=device,
            ),
            is_grasped=Categorical(2, shape=b, dtype=torch.bool, device=device),
            is_placed=Categorical(2, shape=b, dtype=torch.bool, device=device),
            success=Categorical(2, shape=b, dtype=torch.bool, device=device),
            shape=b,
            device=device,
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(*b, 3), dtype=torch.float32, device=device)
        self.reward_spec = Unbounded(shape=(*b, 1), dtype=torch.float32, device=device)
        self._init_batched(num_envs, device, seed)
        # A valid placeholder state until the first reset, drawn without the generator so
        # that ``set_seed(s)`` then ``reset()`` replays ``PointPickPlaceEnv(seed=s).reset()``.
        f32 = {"dtype": torch.float32, "device": device}
        self._gripper = torch.tensor([-0.5, 0.0], **f32).repeat(num_envs, 1)
        self._object = torch.zeros(num_envs, 2, **f32)
        self._goal = torch.tensor([0.5, 0.0], **f32).repeat(num_envs, 1)
        self._vel = torch.zeros(num_envs, 2, **f32)
        self._closed = torch.zeros(num_envs, dtype=torch.bool, device=device)
        self._grasped = torch.zeros(num_envs, dtype=torch.bool, device=device)
        self._t = torch.zeros(num_envs, dtype=torch.long, device=device)

    # ----------------------------------------------------------------- helpers
    @property
    def gripper_xy(self) -> torch.Tensor:
        """Gripper positions, float32 ``[num_envs, 2]`` (a copy)."""
        return self._gripper.clone()

    @property
    def object_xy(self) -> torch.Tensor:
        """Object positions, float32 ``[num_envs, 2]`` (a copy)."""
        return self._object.clone()

    @property
    def goal_xy(self) -> torch.Tensor:
        """Goal positions, float32 ``[num_envs, 2]`` (a copy)."""
        return self._goal.clone()

    @property
    def elapsed_steps(self) -> torch.Tensor:
        """Steps taken in the current episode of every env, int64 ``[num_envs]`` (a copy)."""
        return self._t.clone()

    def set_state(
        self,
        gripper_xy: torch.Tensor | None = None,
        object_xy: torch.Tensor | None = None,
        goal_xy: torch.Tensor | None = None,
        grasped: torch.Tensor | None = None,
    ) -> None:
        """Overwrites parts of the state of every env (for tests and reward plots).

        The velocity is set to zero; the grip state follows ``grasped`` (closed when
        held, open otherwise) when ``grasped`` is given, and a held object is moved
        to the gripper. The step counters are kept.

        Args:
            gripper_xy (torch.Tensor, optional): ``[num_envs, 2]`` or ``[2]``.
            object_xy (torch.Tensor, optional): ``[num_envs, 2]`` or ``[2]``.
            goal_xy (torch.Tensor, optional): ``[num_envs, 2]`` or ``[2]``.
            grasped (torch.Tensor, optional): bool ``[num_envs]`` or ``[]``.

        Examples:
            >>> import torch
            >>> env = PointPickPlaceEnv(num_envs=2, seed=0)
            >>> td = env.reset().set("action", torch.tensor([[0.0, 0.0, 1.0]]).expand(2, 3))
            >>> env.set_state(gripper_xy=torch.tensor([0.0, 0.0]), object_xy=torch.tensor([0.03, 0.0]))
            >>> env.step(td)["next", "is_grasped"]  # closing within the radius grasps
            tensor([True, True])
        """
        for value, state in ((gripper_xy, self._gripper), (object_xy, self._object)):
            if value is not None:
                state.copy_(torch.as_tensor(value, dtype=torch.float32).expand_as(state))
        if goal_xy is not None:
            self._goal.copy_(torch.as_tensor(goal_xy, dtype=torch.float32).expand_as(self._goal))
        if grasped is not None:
            g = torch.as_tensor(grasped, dtype=torch.bool, device=self.device)
            self._grasped.copy_(g.expand_as(self._grasped))
            self._closed.copy_(self._grasped)
        self._object.copy_(torch.where(self._grasped.unsqueeze(-1), self._gripper, self._object))
        self._vel.zero_()

    # -------------------------------------------------------------- EnvBase API
    def _uniform(self, *shape: int) -> torch.Tensor:
        u = torch.rand(*shape, generator=self._gen, device=self.device)
        return u.mul_(2 * ARENA).sub_(ARENA)

    @staticmethod
    def _away_from(anchor: torch.Tensor, candidates: torch.Tensor, min_dist: float) -> torch.Tensor:
        """The first candidate ``[N, C, 2]`` at least ``min_dist`` from ``anchor`` ``[N, 2]``.

        Falls back to ``anchor`` shifted by 0.5 in x towards the centre (distance 0.5,
        inside the arena) when no candidate qualifies (probability < 1e-4).
        """
        far = torch.linalg.vector_norm(candidates - anchor.unsqueeze(1), dim=-1) >= min_dist
        first = far.to(torch.uint8).argmax(1)
        pick = candidates.gather(1, first.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(1)
        fallback = anchor.clone()
        fallback[:, 0] -= torch.where(anchor[:, 0] >= 0, 0.5, -0.5)
        return torch.where(far.any(1, keepdim=True), pick, fallback)

    def _resample(self, mask: torch.Tensor | None) -> None:
        # Always draws for every env (fixed RNG use per reset call, no host sync), then
        # keeps the draws of the masked envs only.
        n = self.num_envs
        obj = self._uniform(n, 2)
        goal = self._away_from(obj, self._uniform(n, _CANDIDATES, 2), _MIN_GOAL_DIST)
        grip = self._away_from(obj, self._uniform(n, _CANDIDATES, 2), _MIN_GRIPPER_DIST)
        if mask is None:
            self._object.copy_(obj)
            self._goal.copy_(goal)
            self._gripper.copy_(grip)
            self._vel.zero_()
            self._closed.zero_()
            self._grasped.zero_()
            self._t.zero_()
        else:
            m2 = mask.unsqueeze(-1)
            torch.where(m2, obj, self._object, out=self._object)
            torch.where(m2, goal, self._goal, out=self._goal)
            torch.where(m2, grip, self._gripper, out=self._gripper)
            self._vel.masked_fill_(m2, 0.0)
            self._closed.masked_fill_(mask, False)
            self._grasped.masked_fill_(mask, False)
            self._t.masked_fill_(mask, 0)

    def _output(self) -> dict[str, torch.Tensor]:
        g2o = self._object - self._gripper
        o2g = self._goal - self._object
        obs = torch.cat(
            [
                self._gripper,
                g2o,
                o2g,
                (self._vel / self.step_size).clamp_(-1.0, 1.0),  # float error at full speed
                self._closed.unsqueeze(-1).to(torch.float32),
                self._grasped.unsqueeze(-1).to(torch.float32),
            ],
            -1,
        )
        d_goal = torch.linalg.vector_norm(o2g, dim=-1)
        speed = torch.linalg.vector_norm(self._vel, dim=-1)
        placed = d_goal <= self.place_threshold
        success = placed & (speed < self.still_speed)
        out = {
            "observation": obs,
            "is_grasped": self._grasped.clone(),
            "is_placed": placed,
            "success": success,
        }
        if self._dense:
            out["_dense"] = self._dense_reward(g2o, d_goal, speed, placed, success)
        return out

    def _dense_reward(
        self,
        g2o: torch.Tensor,
        d_goal: torch.Tensor,
        speed: torch.Tensor,
        placed: torch.Tensor,
        success: torch.Tensor,
    ) -> torch.Tensor:
        grasped = self._grasped.to(torch.float32)
        reach = 1 - torch.tanh(DENSE_DISTANCE_SCALE * torch.linalg.vector_norm(g2o, dim=-1))
        place = 1 - torch.tanh(DENSE_DISTANCE_SCALE * d_goal)
        static = 1 - torch.tanh(5.0 * speed / self.step_size)
        reward = reach + grasped + grasped * place + placed.to(torch.float32) * static
        reward = torch.where(success, 5.0, reward)
        return reward.div_(5.0).unsqueeze(-1)

    def _reset_output(self) -> dict[str, torch.Tensor]:
        out = self._output()
        out.pop("_dense", None)  # the dense reward is a step output, not an observation
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if action.shape != (self.num_envs, 3):
            action = action.reshape(self.num_envs, 3)
        action = action.to(torch.float32).clamp(-1.0, 1.0)
        # In-place state updates (no nn.Module.__setattr__ on the hot path); the outputs
        # are fresh tensors, never views of the state.
        pos, vel, grasped = self._gripper, self._vel, self._grasped
        cmd_closed = action[:, 2] > 0
        closing = cmd_closed & ~self._closed
        grasped.logical_and_(cmd_closed)  # opening releases
        scale = self.step_size * (1 - self.inertia)
        command = action[:, :2].mul_(scale)
        if self.object_mass != 1.0:
            command.mul_(torch.where(grasped, 1.0 / self.object_mass, 1.0).unsqueeze(-1))
        if self.inertia:
            command.add_(vel, alpha=self.inertia)
        new_pos = command.add_(pos).clamp_(-ARENA, ARENA)
        torch.sub(new_pos, pos, out=vel)
        pos.copy_(new_pos)
        near = torch.linalg.vector_norm(self._object - pos, dim=-1) <= self.grasp_radius
        grasped.logical_or_(closing.logical_and_(near))
        torch.where(grasped.unsqueeze(-1), pos, self._object, out=self._object)
        self._closed.copy_(cmd_closed)
        self._t.add_(1)

        out = self._output()
        terminated = out["success"].unsqueeze(-1)  # a fresh tensor, no aliasing
        truncated = (self._t >= self.max_steps).unsqueeze_(-1).logical_and_(~terminated)
        dense = out.pop("_dense", None)
        out["reward"] = terminated.to(torch.float32) if dense is None else dense
        out["terminated"] = terminated
        out["truncated"] = truncated
        out["done"] = terminated | truncated
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_envs={self.num_envs}, variant={self.variant!r}, "
            f"params={self.params}, max_steps={self.max_steps}, "
            f"reward_mode={self.reward_mode!r}, device={self.device})"
        )


def make_demos(
    num_episodes: int,
    variant: str = "train",
    seed: int = 0,
    max_steps: int = 100,
    device: torch.device | str | None = None,
    **env_kwargs: Any,
) -> TensorDict:
    """Successful scripted episodes, one row per transition, in the layout the trainer uses.

    Rolls out ``TransformedEnv(PointPickPlaceEnv(...), StageIndicatorTransform(
    FAMILY.indicators))`` with :func:`scripted_action`
    and keeps the first episode of every env that ends in success, until
    ``num_episodes`` are collected. Observations therefore have ``OBS_DIM + 2`` = 12
    columns, as :meth:`~torchrl_drs.buffers.StageBuffers.add_demos` and the
    trainer's ``demos=`` option (a ``.pt`` of ``td.to_dict()``) expect.

    Args:
        num_episodes (int): number of successful episodes to return (``>= 1``).
        variant (str): env variant (:data:`VARIANTS`). Defaults to ``"train"``.
        seed (int): env seed. Defaults to ``0``.
        max_steps (int): episode time limit. Defaults to ``100``.
        device (torch.device, optional): device of the env and the result.
        **env_kwargs: further :class:`PointPickPlaceEnv` arguments (e.g. ``grasp_radius``).

    Returns:
        A flat TensorDict ``[n_rows]`` with the rollout's keys (``"observation"``,
        ``"action"``, ``"stage"``, ``("next", "observation")``, ``("next", "stage")``,
        ``("next", "success")``, ...) and ``"episode"`` (int64, ``0..num_episodes-1``,
        rows of an episode contiguous and in time order).

    Examples:
        >>> demos = make_demos(4, variant="test", seed=0)
        >>> demos["next", "observation"].shape[-1], demos["episode"].unique().tolist()
        (12, [0, 1, 2, 3])
        >>> int(demos["next", "success"].sum()), int(demos["next", "stage"].max())
        (4, 3)
    """
    from torchrl.envs import TransformedEnv

    from torchrl_drs.stages import StageIndicatorTransform

    if num_episodes < 1:
        raise ValueError(f"make_demos: num_episodes must be >= 1, got {num_episodes}.")
    n_envs = min(max(16, math.ceil(1.1 * num_episodes)), 4096)
    env = TransformedEnv(
        PointPickPlaceEnv(
            n_envs, variant=variant, max_steps=max_steps, device=device, seed=seed, **env_kwargs
        ),
        StageIndicatorTransform(dict(FAMILY.indicators), success_key=FAMILY.success_key),
    )
    step_size = env.base_env.step_size

    def policy(td: TensorDictBase) -> TensorDictBase:
        return td.set("action", scripted_action(td["observation"], step_size=step_size))

    from torchrl_drs.demos import rollout_demos

    return rollout_demos(env, policy, num_episodes, max_steps)


def _write_demos(
    num: int,
    out: str | os.PathLike,
    *,
    seed: int = 0,
    max_attempts: int | None = None,
    verbose: bool = True,
    **env_kwargs: Any,
) -> dict[str, float]:
    """:func:`make_demos` saved as a ``.pt`` of ``td.to_dict()`` (what ``demos=`` reads)."""
    del max_attempts  # make_demos bounds its own rollouts
    start = time.perf_counter()
    demos = make_demos(num, seed=seed, **env_kwargs)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(demos.to_dict(), out)
    stats = {
        "demos": num,
        "attempts": num,
        "success_rate": 1.0,
        "seconds": time.perf_counter() - start,
        "steps_per_demo": demos.numel() / num,
    }
    if verbose:
        print(f"[demos] {num} scripted demos ({demos.numel()} transitions) -> {out}")
    return stats


#: The family, declared once (see :class:`~torchrl_drs.envs.family.TaskFamily`).
FAMILY = register_family(
    TaskFamily(
        name="point_pick_place",
        indicators={"grasped": "is_grasped", "placed": "is_placed"},
        success_key="success",
        horizon=100,
        env_target="torchrl_drs.envs.toy.point_pick_place.PointPickPlaceEnv",
        split_option="variant",
        splits={"train": "train", "test": "test"},
        demo_writer=_write_demos,
        demo_count=100,
        description="2D point gripper: grasp an object and carry it to a goal (pure torch)",
    )
)
