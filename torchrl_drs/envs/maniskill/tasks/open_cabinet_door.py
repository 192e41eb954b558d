"""The open-cabinet-door task family on ManiSkill3 (docs/method.md §7): a mobile robot opens a door.

The family's reward design, on one screen:

- stage 1, ``grasped``: both fingers touch the target door's handle, each with a
  contact force >= 0.5 N pointing into it (ManiSkill's ``Fetch.is_grasping`` on the
  handle link), info key ``handle_grasped``;
- stage 2, ``open``: the door's joint beyond :data:`OPEN_FRACTION` (90%) of its range
  (ManiSkill's ``open_enough``, whose own threshold is 75%), info key ``open_enough``;
- success (stage 3): ManiSkill's own, open enough and the door static (< 0.1 m/s and
  < 1 rad/s), info key ``success``.

With the monotone stage closure, "open" implies "grasped" (a door opened without a
grasp still counts as stage 2).

Robot: Fetch (ManiSkill3's mobile manipulator; the paper used a mobile Panda that
ManiSkill3 does not ship). Control mode ``pd_joint_vel``, the closest Fetch offers to
the paper's "joint velocities of the arm and the base + gripper": a 13-d action =
7 arm joint velocities (rad/s, [-1, 1]), 1 gripper position, 3 body joint position
deltas (head pan, head tilt, torso lift: the torso is useful, the head moves no
camera here), 2 base velocities (forward m/s, turn rad/s). Horizon 100.

Observations: ManiSkill's state (robot qpos/qvel, gripper pose, gripper-to-handle
vector, door angle, handle position) plus what the reference added so that one layout
serves every cabinet: both finger positions, the door's joint axis (world frame), the
door link's pose, the normalised angle still to open, the door link's linear and
angular velocities, the handle's orientation (1 = vertical bar), and the distances from
each finger to the handle.

:class:`OpenCabinetDoorSetEnv` (``OpenCabinetDoorSet-v1``) is ManiSkill's
``OpenCabinetDoorEnv`` (robot placement, closing every door at reset, success, dense
reward, unchanged) with the cabinet set made a choice: ``cabinets="generated"``
(offline, :mod:`torchrl_drs.envs.maniskill.assets.cabinets`: 4 training / 6 test doors) or
``"partnet"`` (downloaded PartNet-Mobility cabinets: the reference implementation's
1000, 1065 for training and 1034, 1052, 1078 for test). ``reward=dense`` is
ManiSkill's own cabinet reward (reach + open progress; success 5, normalised by 5),
which applies to doors as it is (their angles start at 0, like ManiSkill's).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torchrl_drs.envs.family import TaskFamily, register_family
from torchrl_drs.envs.maniskill.vulkan import ensure_vulkan_icd

ensure_vulkan_icd()  # before SAPIEN / ManiSkill are imported (they create the Vulkan device)

import sapien
from mani_skill.envs.tasks.mobile_manipulation.open_cabinet_drawer import (
    CABINET_COLLISION_BIT,
    OpenCabinetDoorEnv,
)
from mani_skill.utils import common
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs import Articulation, Link

from torchrl_drs.envs.maniskill.assets._partnet_layout import (
    downloaded_urdfs,
    load_partnet_set,
    maniskill_partnet_table,
)
from torchrl_drs.envs.maniskill.assets.cabinets import generate_cabinet_set, handle_centre
from torchrl_drs.envs.maniskill.tasks._common import (
    init_base_env,
    partnet_builder,
    select_models,
)

__all__ = [
    "CABINET_CHOICES",
    "ENV_ID",
    "OPEN_FRACTION",
    "PARTNET_TEST_IDS",
    "PARTNET_TRAIN_IDS",
    "OpenCabinetDoorSetEnv",
    "cabinet_set",
    "open_by_force",
]

ENV_ID = "OpenCabinetDoorSet-v1"
OPEN_FRACTION = 0.9
#: the reference implementation's PartNet-Mobility cabinets (multi-door only)
PARTNET_TRAIN_IDS = ("1000", "1065")
PARTNET_TEST_IDS = ("1034", "1052", "1078")
CABINET_CHOICES = ("generated", "partnet")


def cabinet_set(
    cabinets: str, split: str, *, cache: str | None = None
) -> tuple[dict[str, Any], dict[str, Path]]:
    """The model table and URDF paths of a cabinet set for ``split`` (train | test).

    Examples:
        >>> import tempfile
        >>> table, urdfs = cabinet_set("generated", "test", cache=tempfile.mkdtemp())
        >>> len(table), sum(m["num_target_links"] for m in table.values())
        (3, 6)
    """
    if cabinets not in CABINET_CHOICES:
        raise ValueError(f"cabinets must be one of {list(CABINET_CHOICES)}, got {cabinets!r}.")
    if split not in ("train", "test"):
        raise ValueError(f"split must be 'train' or 'test', got {split!r}.")

    if cabinets == "generated":
        return load_partnet_set(
            generate_cabinet_set(split, root=cache), "info_cabinet_door_train.json"
        )
    table = maniskill_partnet_table("info_cabinet_door_train.json")
    ids = list(PARTNET_TRAIN_IDS if split == "train" else PARTNET_TEST_IDS)
    urdfs = downloaded_urdfs(ids, "cabinets", split, "partnet_mobility_cabinet")
    return {m: table[m] for m in ids}, urdfs


@register_env(ENV_ID, max_episode_steps=100)
class OpenCabinetDoorSetEnv(OpenCabinetDoorEnv):
    """ManiSkill's OpenCabinetDoor on a chosen cabinet set (see the module docs).

    Args (beyond ManiSkill's): ``cabinets`` (generated | partnet), ``split``
    (train | test), ``model_ids`` (a subset; None: all), ``cabinet_cache`` (where
    generated sets go).

    Examples:
        >>> from mani_skill.utils.registration import REGISTERED_ENVS
        >>> REGISTERED_ENVS[ENV_ID].cls is OpenCabinetDoorSetEnv, OpenCabinetDoorSetEnv.min_open_frac
        (True, 0.9)
        >>> import gymnasium as gym
        >>> env = gym.make("OpenCabinetDoorSet-v1", cabinets="generated", split="test",
        ...                obs_mode="state", control_mode="pd_joint_vel")  # doctest: +SKIP
        >>> from torchrl_drs.envs import ManiSkillEnv
        >>> env = ManiSkillEnv("OpenCabinetDoorSet-v1", num_envs=2, control_mode="pd_joint_vel",
        ...                    cabinets="generated", split="train", max_episode_steps=100)  # doctest: +SKIP
    """

    min_open_frac = OPEN_FRACTION

    def __init__(
        self,
        *args: Any,
        cabinets: str = "generated",
        split: str = "train",
        model_ids: list[str] | None = None,
        cabinet_cache: str | None = None,
        robot_uids: str = "fetch",
        robot_init_qpos_noise: float = 0.02,
        reconfiguration_freq: int | None = None,
        num_envs: int = 1,
        **kwargs: Any,
    ) -> None:
        table, self.urdf_paths = cabinet_set(cabinets, split, cache=cabinet_cache)
        table = select_models(table, model_ids, f"{cabinets!r} {split} cabinet set")
        if cabinets == "partnet" and kwargs.get("render_backend") == "none":
            # PartNet-Mobility handles are meshes of the door link, found (ManiSkill's
            # way) by their render shapes' names: they need a render system.
            kwargs["render_backend"] = "gpu" if torch.cuda.is_available() else "cpu"
            warnings.warn(
                "cabinets='partnet': render_backend='none' has no render meshes to find "
                f"the handles in; using render_backend={kwargs['render_backend']!r}.",
                stacklevel=2,
            )
        # OpenCabinetDrawerEnv.__init__ reads ManiSkill's own table; its other lines follow.
        self.model_table = table
        self.robot_init_qpos_noise = robot_init_qpos_noise
        self.all_model_ids = np.array(list(table))
        init_base_env(
            self,
            args,
            kwargs,
            robot_uids=robot_uids,
            reconfiguration_freq=reconfiguration_freq,
            num_envs=num_envs,
        )

    def _builder(self, model_id: str) -> Any:
        info = self.model_table[model_id]
        return partnet_builder(
            self.scene, self.urdf_paths[model_id], info["scale"], info.get("density")
        )

    def _load_cabinets(self, joint_types: list[str]) -> None:
        # OpenCabinetDrawerEnv._load_cabinets with the builder above; it also keeps,
        # per scene, the link to grasp (generated: the handle link; PartNet-Mobility,
        # whose handles are meshes of the door link: the door link), the handle's
        # centre and extents in the door's frame, and gives every generated door its
        # own joint friction and damping.
        model_ids = self._batched_episode_rng.choice(self.all_model_ids)
        link_ids = self._batched_episode_rng.randint(0, 2**31)
        self._cabinets, doors, grips, centres, extents = [], [], [], [], []
        self.model_ids_loaded = [str(m) for m in model_ids]
        for i, model_id in enumerate(self.model_ids_loaded):
            builder = self._builder(model_id)
            builder.set_scene_idxs(scene_idxs=[i])
            builder.initial_pose = sapien.Pose(p=[0, 0, 0], q=[1, 0, 0, 0])
            cabinet = builder.build(name=f"{model_id}-{i}")
            self.remove_from_state_dict_registry(cabinet)
            for link in cabinet.links:
                link.set_collision_group_bit(group=2, bit_idx=CABINET_COLLISION_BIT, bit=1)
            self._cabinets.append(cabinet)
            targets = [
                link
                for link, joint in zip(cabinet.links, cabinet.joints, strict=True)
                if joint.type[0] in joint_types
            ]
            door = targets[link_ids[i] % len(targets)]
            doors.append(door)
            design = self.model_table[model_id].get("design")
            if design is not None:
                for spec in design["doors"]:
                    joint = cabinet.links_map[spec["link"]].joint
                    joint.set_friction(spec["friction"])
                    joint.set_drive_properties(0.0, spec["damping"])
                spec = next(d for d in design["doors"] if door.name.endswith(d["link"]))
                grips.append(cabinet.links_map[spec["handle_link"]])
                centres.append(handle_centre(spec))
                hd = spec["handle"]
                thick, length = 2 * hd["radius"], hd["length"]
                vertical = hd["orientation"] == "vertical"
                extents.append((thick, thick, length) if vertical else (thick, length, thick))
            else:
                mesh = door.generate_mesh(
                    filter=lambda _, shape: "handle" in shape.name, mesh_name="handle"
                )[0]
                grips.append(door)
                centres.append(mesh.bounding_box.center_mass)
                extents.append(mesh.bounding_box.extents)
        self.cabinet = Articulation.merge(self._cabinets, name="cabinet")
        self.add_to_state_dict_registry(self.cabinet)
        self.handle_link = Link.merge(doors, name="handle_link")  # ManiSkill's name: the door
        # Link.merge also merges the links' joints and fails on the handles' fixed
        # joints; the contact query needs only the bodies.
        self.grasp_link = Link.create(
            [body for link in grips for body in link._objs],
            scene=self.scene,
            scene_idxs=torch.cat([link._scene_idxs for link in grips]),
        )
        self.grasp_link.name = "grasp_link"
        self.handle_link_pos = common.to_tensor(np.array(centres), device=self.device).float()
        self._handle_extents = common.to_tensor(np.array(extents), device=self.device).float()
        self.handle_link_goal = actors.build_sphere(
            self.scene,
            radius=0.02,
            color=[0, 1, 0, 1],
            name="handle_link_goal",
            body_type="kinematic",
            add_collision=False,
            initial_pose=sapien.Pose(p=[0, 0, 0], q=[1, 0, 0, 0]),
        )

    def _after_reconfigure(self, options: dict) -> None:
        super()._after_reconfigure(options)  # cabinet heights, target_qpos
        self.door_qmin = self.handle_link.joint.limits[..., 0].reshape(-1)  # once, not per step
        # The handle's orientation in the world, from its extents in the door's frame
        # (PartNet-Mobility's link frames are y-up; the generated ones are z-up). The
        # doors are closed here, as built.
        rot = self.handle_link.pose.to_transformation_matrix()[:, :3, :3]
        world = (rot.abs() @ self._handle_extents[..., None]).squeeze(-1)
        self.handle_vertical = (world[:, 2] >= world[:, :2].amax(-1)).float()[:, None]
        self.door_rot_closed = rot
        # the hinge's axis in the world: the cabinet only ever moves up and down
        self.door_axis = self.handle_link.joint.get_global_pose().to_transformation_matrix()[
            :, :3, 0
        ]

    def evaluate(self) -> dict[str, torch.Tensor]:
        info = super().evaluate()
        info["handle_grasped"] = self.agent.is_grasping(self.grasp_link)
        return info

    def _get_obs_extra(self, info: dict) -> dict[str, torch.Tensor]:
        obs = super()._get_obs_extra(info)
        if "state" not in self.obs_mode:
            return obs
        door = self.handle_link
        qmin = self.door_qmin
        q = door.joint.qpos.reshape(-1)
        target = self.target_qpos.reshape(-1)
        fingers = (self.agent.finger1_link.pose.p, self.agent.finger2_link.pose.p)
        handle = info["handle_link_pos"]
        obs.update(
            left_finger_pos=fingers[0],
            right_finger_pos=fingers[1],
            target_joint_axis=self.door_axis,
            target_link_pose=door.pose.raw_pose,
            remaining_open=((target - q) / (target - qmin)).unsqueeze(-1),
            target_link_vel=torch.cat([door.linear_velocity, door.angular_velocity], -1),
            handle_vertical=self.handle_vertical,
            finger_handle_dist=torch.stack(
                [torch.linalg.norm(f - handle, dim=-1) for f in fingers], -1
            ),
        )
        return obs


def open_by_force(base: Any, stiffness: float = 200.0, damping: float = 20.0) -> None:
    """Drives the target door towards just past its target angle (a test/debug aid).

    Examples:
        >>> import gymnasium as gym
        >>> env = gym.make(ENV_ID, num_envs=1)  # doctest: +SKIP
        >>> open_by_force(env.unwrapped)  # doctest: +SKIP
    """
    joint = base.handle_link.joint
    qmax = joint.limits[..., 1].reshape(-1)
    joint.set_drive_properties(stiffness, damping)
    joint.set_drive_target(torch.minimum(base.target_qpos.reshape(-1) + 0.05, qmax))


_ARM_IDX = [5, 7, 8, 9, 10, 11, 12]  # Fetch's arm joints in its qpos order (base: 0-2)
_ROLLS = [8, 10, 12]  # upperarm, forearm and wrist roll: continuous joints


def _rotation(q: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()  # ManiSkill: wxyz


def _script_state(base: Any) -> dict[str, Any]:
    # what the script keeps per env object: the robot's Pinocchio model (rebuilt with
    # the robot at each reconfiguration) and the per-episode plan
    robot = base.agent.robot._objs[0]
    state = getattr(base, "_drs_door_script", None)
    if state is None or state["robot"] is not robot:
        links = [link.name for link in robot.links]
        state = {
            "robot": robot,
            "model": robot.create_pinocchio_model(),
            "gripper": links.index(base.agent.tcp._objs[0].name),
            "limits": np.asarray(robot.get_qlimits(), dtype=np.float64),  # [dof, 2]
        }
        base._drs_door_script = state
    return state


def _point_jacobian(st: dict[str, Any], q: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The arm joints' 6 x 7 Jacobian of the gripper link's twist, linear part at ``point``."""
    model = st["model"]
    model.compute_full_jacobian(q)
    jac = model.get_link_jacobian(st["gripper"], local=False)[:, _ARM_IDX]
    # Pinocchio's world-frame linear rows are the velocity of the point at the world
    # origin; a point moving with the link has v + w x point
    return np.concatenate([jac[:3] + np.cross(jac[3:].T, point).T, jac[3:]])


def _solve_ik(
    st: dict[str, Any], q0: np.ndarray, pose: np.ndarray, iters: int = 100
) -> tuple[np.ndarray, float]:
    """Arm joints putting the gripper link at ``pose`` (4 x 4, world), within joint limits.

    Damped least squares on the Pinocchio model, clamped to the limits at every step
    (SAPIEN's ``compute_inverse_kinematics`` ignores limits, and stalled here).
    Returns the joints and the remaining pose error (m + rad).
    """
    from scipy.spatial.transform import Rotation

    model, q = st["model"], np.array(q0, dtype=np.float64)
    lo, hi = st["limits"][:, 0], st["limits"][:, 1]
    for _ in range(iters):
        model.compute_forward_kinematics(q)
        now = model.get_link_pose(st["gripper"])
        p_now, r_now = np.asarray(now.p, dtype=np.float64), _rotation(np.asarray(now.q))
        err = np.concatenate(
            [pose[:3, 3] - p_now, Rotation.from_matrix(pose[:3, :3] @ r_now.T).as_rotvec()]
        )
        if np.linalg.norm(err) < 1e-3:
            break
        jac = _point_jacobian(st, q, p_now)
        step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-3 * np.eye(6), err)
        q[_ARM_IDX] = np.clip(q[_ARM_IDX] + np.clip(step, -0.3, 0.3), lo[_ARM_IDX], hi[_ARM_IDX])
    return q, float(np.linalg.norm(err))


def _joint_error(target: np.ndarray, q: np.ndarray) -> np.ndarray:
    err = target - q
    err[_ROLLS] = (err[_ROLLS] + np.pi) % (2 * np.pi) - np.pi  # continuous joints
    # the gripper is symmetric under a half turn about its approach axis
    err[_ARM_IDX[-1]] = (err[_ARM_IDX[-1]] + np.pi / 2) % np.pi - np.pi / 2
    return err


def _plan(
    st: dict[str, Any],
    qpos: np.ndarray,
    handle: np.ndarray,
    rot: np.ndarray,
    mid_local: np.ndarray,
    away: float,
) -> None:
    """Picks a stand point for the base and the arm's pre-grasp joints (privileged planning).

    Tries stand points in front of the handle (distance, and a sideways shift away from
    the hinge, so that the opening door clears the robot) until the gripper reaches
    both the pre-grasp pose (15 cm in front of the handle) and the grasp pose from it.
    """
    best = None
    for dist in (0.8, 0.7, 0.9, 0.6, 1.0):
        for side in (0.15, 0.0, 0.3):
            q = np.array(qpos, dtype=np.float64)
            q[:3] = handle[0] - dist, handle[1] + side * away, 0.0
            pose = np.eye(4)
            pose[:3, :3] = rot
            pose[:3, 3] = handle - rot @ mid_local
            q_grasp, e_grasp = _solve_ik(st, q, pose)
            pose[:3, 3] -= 0.15 * rot[:, 0]
            q_pre, e_pre = _solve_ik(st, q_grasp, pose)
            # reachable first, then the shortest arm motion (it bounds the time to get there)
            travel = float(np.abs(_joint_error(q_pre, qpos)[_ARM_IDX]).max())
            score = (e_grasp + e_pre > 0.01, travel + e_grasp + e_pre)
            if best is None or score < best[0]:
                best = (score, q[:2].copy(), q_pre)
    st["plan"].update(stand=best[1], q_pre=best[2], reachable=not best[0][0])


def scripted_action(base: Any, phase: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
    """One step of a drive-grasp-pull state machine in ``pd_joint_vel`` (CPU env, 1 scene).

    Reads privileged state, as a demonstrator may: the handle's centre and orientation,
    the door's hinge axis and pose. At the first step it plans (:func:`_plan`) a stand
    point for the base and the arm's joints for a pre-grasp pose 15 cm in front of the
    handle (IK on the robot's Pinocchio model). Phases: 0 drive the base there and
    face the cabinet, the arm already moving to its pre-grasp joints; 1 finish that arm
    motion; 2 approach the handle (differential IK on the finger midpoint); 3 close
    the gripper; 4 pull the handle round the hinge (the target leads the handle by
    0.6 rad along its arc, the gripper turning with the door, the base helping; a lost
    handle sends it back to phase 2); 5 hold still (the door must come to rest).
    Grasps every handle; opens the door within the 100-step horizon in about a third
    of the training episodes (36% over 558) and more often on the test cabinets.

    Returns:
        the action ``[1, 13]`` and the next phase.

    Examples:
        >>> import gymnasium as gym
        >>> env = gym.make(ENV_ID, num_envs=1, control_mode="pd_joint_vel")  # doctest: +SKIP
        >>> _ = env.reset(seed=0)  # doctest: +SKIP
        >>> action, phase = scripted_action(env.unwrapped, np.asarray(0))  # doctest: +SKIP
    """
    from scipy.spatial.transform import Rotation

    st = _script_state(base)
    p = int(phase)
    if p == 0 and (int(base.elapsed_steps[0]) == 0 or "plan" not in st):  # a new episode
        st["plan"] = {}
    plan = st["plan"]
    robot = base.agent.robot
    qpos = robot.get_qpos()[0].numpy().astype(np.float64)
    gripper = base.agent.tcp.pose.raw_pose[0].numpy().astype(np.float64)
    g_pos, g_rot = gripper[:3], _rotation(gripper[3:])
    mid = ((base.agent.finger1_link.pose.p + base.agent.finger2_link.pose.p) / 2)[0].numpy()
    handle = base.handle_link_positions()[0].numpy().astype(np.float64)
    door = base.handle_link
    hinge = door.joint.get_global_pose()
    axis = base.door_axis[0].numpy().astype(np.float64)
    # the door's turn since it was closed (link frames differ between cabinet sets)
    turned = _rotation(door.pose.raw_pose[0, 3:].numpy()) @ base.door_rot_closed[0].numpy().T
    # gripper x = approach (into the cabinet, +x: ManiSkill faces its front to -x),
    # y = finger closing: across the bar
    grasp_rot = turned @ (
        np.eye(3)
        if bool(base.handle_vertical[0, 0])
        else Rotation.from_euler("x", 90, degrees=True).as_matrix()
    )
    base_pose = base.agent.base_link.pose.raw_pose[0].numpy()
    base_xy = base_pose[:2].astype(np.float64)
    base_yaw = Rotation.from_quat([*base_pose[4:], base_pose[3]]).as_euler("xyz")[2]
    mid_local = g_rot.T @ (mid - g_pos)  # the finger midpoint in the gripper's frame
    grip, drive = 1.0, np.zeros(2)
    arm = np.zeros(7)
    target = None  # a finger-midpoint target for differential IK, with target_rot

    if p == 0:
        if "stand" not in plan:
            _plan(st, qpos, handle, grasp_rot, mid_local, np.sign(axis[2]))
            plan["t"] = 0
        d = plan["stand"] - base_xy
        dist = float(np.linalg.norm(d))
        heading = np.arctan2(d[1], d[0]) if dist > 0.08 else 0.0
        err = (heading - base_yaw + np.pi) % (2 * np.pi) - np.pi
        forward = np.clip(3 * dist, 0, 1) * max(0.0, np.cos(err)) if dist > 0.08 else 0.0
        drive = np.array([forward, np.clip(2 * err, -1, 1)])
        if dist <= 0.08 and abs(err) < 0.1:
            p = 1
    if p <= 1:  # the arm moves to its pre-grasp joints while the base drives
        plan["t"] += p
        err = _joint_error(plan["q_pre"], qpos)
        arm = np.clip(4 * err[_ARM_IDX], -1, 1)
        if p == 1 and (np.abs(err[_ARM_IDX]).max() < 0.05 or plan["t"] > 40):
            p, plan["t"] = 2, 0
    if p == 2:
        plan["t"] += 1
        target, target_rot = handle, grasp_rot
        if np.linalg.norm(mid - handle) < 0.02 or plan["t"] > 25:
            p, plan["t"] = 3, 0
    if p == 3:
        plan["t"] += 1
        grip = -1.0
        target, target_rot = handle, grasp_rot
        if plan["t"] > 3:
            p = 4
    if p == 4:
        grip = -1.0
        lead = Rotation.from_rotvec(axis * 0.6).as_matrix()
        pivot = hinge.raw_pose[0, :3].numpy()
        target, target_rot = pivot + lead @ (handle - pivot), lead @ grasp_rot
        if bool(base.evaluate()["open_enough"][0]):
            p = 5
        elif np.linalg.norm(mid - handle) > 0.04:  # lost the handle: approach it again
            p, plan["t"], grip = 2, 0, 1.0
            target, target_rot = handle - 0.05 * grasp_rot[:, 0], grasp_rot
    if p == 5:
        grip = -1.0
    if target is not None:
        flipped = target_rot @ np.diag([1.0, -1.0, -1.0])  # the same grasp, fingers swapped
        if np.trace(flipped @ g_rot.T) > np.trace(target_rot @ g_rot.T):
            target_rot = flipped
        jac = _point_jacobian(st, qpos, mid)
        if p == 4:  # pulling: the base helps (forward speed, turn rate) besides the arm
            ez = np.array([0.0, 0.0, 1.0])
            forward = np.array([np.cos(base_yaw), np.sin(base_yaw), 0.0])
            turn = np.cross(ez, mid - np.array([*base_xy, 0.0]))
            jac = np.concatenate([jac, np.stack([np.r_[forward, 0, 0, 0], np.r_[turn, ez]], 1)], 1)
        twist = np.concatenate(
            [
                np.clip(6 * (target - mid), -1, 1),
                4 * Rotation.from_matrix(target_rot @ g_rot.T).as_rotvec(),
            ]
        )
        sol = jac.T @ np.linalg.solve(jac @ jac.T + 1e-2 * np.eye(6), twist)
        sol = sol / max(1.0, float(np.abs(sol).max()))
        arm = sol[:7]
        if p == 4:
            drive = np.array([sol[7], sol[8] / 3.14])
    action = np.concatenate([arm, [grip, 0.0, 0.0, 0.0], drive])  # head and torso stay
    return torch.as_tensor(action, dtype=torch.float32).reshape(1, 13), np.asarray(p)


#: The family, declared once: configs, ``drs-demos``, the trainer's checks and the tests
#: read it (see :class:`~torchrl_drs.envs.family.TaskFamily`).
FAMILY = register_family(
    TaskFamily(
        name="open_cabinet_door",
        indicators={"grasped": "handle_grasped", "open": "open_enough"},
        success_key="success",
        horizon=100,
        env_id=ENV_ID,
        control_mode="pd_joint_vel",
        asset_option="cabinets",
        asset_choices=CABINET_CHOICES,
        scripted_policy=scripted_action,
        demo_count=200,
        demo_attempts=(4, 20),
        description="open a cabinet door to 90% of its range (generated / PartNet-Mobility cabinets); Fetch",
    )
)
