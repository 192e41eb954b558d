"""The turn-faucet task family on ManiSkill3 (docs/method.md §7): turn a faucet's handle.

The family's reward design, on one screen:

- stage 1, ``handle_moving``: the target handle's joint turns towards its target,
  joint velocity > :data:`MOVING_SPEED` (0.01 rad/s, the paper's definition; the
  reference implementation's "angle grew by > 1e-3 rad in a control step" is 0.02
  rad/s at 20 Hz: we use the simulator's joint velocity, which needs no memory of
  the previous step);
- success (stage 2): ManiSkill's own, the joint angle beyond 90% of its range.

Panda arm, ``pd_ee_delta_pose`` (delta end-effector pose + gripper), horizon 100,
state observations. Besides ManiSkill's TurnFaucet observations, the state holds what
the reference added for this family: the handle's current centre of mass, both
finger centres and the handle's joint velocity.

:class:`TurnFaucetSetEnv` (``TurnFaucetSet-v1``) is ManiSkill's ``TurnFaucetEnv``
(episode initialisation, target angle, success, unchanged) with the faucet set made a
choice: ``faucets="generated"`` (offline, :mod:`torchrl_drs.envs.maniskill.assets.faucets`: 10
training / 50 test designs) or ``"partnet"`` (downloaded PartNet-Mobility faucets:
the reference implementation's 10 training ids, the other 50 of ManiSkill's faucet
table for test). ManiSkill's TurnFaucet has only a sparse reward; ``reward=dense``
is our comparator (:meth:`TurnFaucetSetEnv.compute_dense_reward`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from torchrl_drs.envs.family import TaskFamily, register_family
from torchrl_drs.envs.maniskill.vulkan import ensure_vulkan_icd

ensure_vulkan_icd()  # before SAPIEN / ManiSkill are imported (they create the Vulkan device)

import sapien
from mani_skill.envs.tasks.tabletop.turn_faucet import TurnFaucetEnv
from mani_skill.envs.utils import randomization
from mani_skill.utils import common
from mani_skill.utils.registration import register_env
from mani_skill.utils.scene_builder.table.scene_builder import TableSceneBuilder
from mani_skill.utils.structs.articulation import Articulation
from mani_skill.utils.structs.link import Link
from mani_skill.utils.structs.pose import Pose

from torchrl_drs.envs.maniskill.assets._partnet_layout import (
    downloaded_urdfs,
    load_partnet_set,
    maniskill_partnet_table,
)
from torchrl_drs.envs.maniskill.assets.faucets import generate_faucet_set, handle_tip
from torchrl_drs.envs.maniskill.tasks._common import (
    init_base_env,
    partnet_builder,
    select_models,
)

__all__ = [
    "ENV_ID",
    "MOVING_SPEED",
    "PARTNET_TRAIN_IDS",
    "TurnFaucetSetEnv",
    "faucet_set",
]

ENV_ID = "TurnFaucetSet-v1"
MOVING_SPEED = 0.01  # rad/s
#: the reference implementation's training faucets (PartNet-Mobility ids)
PARTNET_TRAIN_IDS = ("5028", "5063", "5034", "5000", "5006", "5039", "5056", "5020", "5027", "5041")
FAUCET_CHOICES = ("generated", "partnet")


def faucet_set(
    faucets: str, split: str, *, cache: str | None = None
) -> tuple[dict[str, Any], dict[str, Path]]:
    """The model table and URDF paths of a faucet set for ``split`` (train | test).

    Examples:
        >>> import tempfile
        >>> table, urdfs = faucet_set("generated", "train", cache=tempfile.mkdtemp())
        >>> len(table), urdfs["faucet-train-000"].name
        (10, 'mobility_cvx.urdf')
    """
    if faucets not in FAUCET_CHOICES:
        raise ValueError(f"faucets must be one of {list(FAUCET_CHOICES)}, got {faucets!r}.")
    if split not in ("train", "test"):
        raise ValueError(f"split must be 'train' or 'test', got {split!r}.")

    if faucets == "generated":
        return load_partnet_set(generate_faucet_set(split, root=cache), "info_faucet_train.json")
    table = maniskill_partnet_table("info_faucet_train.json")
    ids = [m for m in table if (m in PARTNET_TRAIN_IDS) == (split == "train")]
    urdfs = downloaded_urdfs(ids, "faucets", split, "partnet_mobility_faucet")
    return {m: table[m] for m in ids}, urdfs


@register_env(ENV_ID, max_episode_steps=100)
class TurnFaucetSetEnv(TurnFaucetEnv):
    """ManiSkill's TurnFaucet on a chosen faucet set (see the module docs).

    Args (beyond ManiSkill's): ``faucets`` (generated | partnet), ``split``
    (train | test), ``model_ids`` (a subset; None: all), ``faucet_cache`` (where
    generated sets go). The robot defaults to ``panda`` (ManiSkill's default,
    the wrist-camera Panda, renders a camera every step).

    Examples:
        >>> from mani_skill.utils.registration import REGISTERED_ENVS
        >>> REGISTERED_ENVS[ENV_ID].cls is TurnFaucetSetEnv, TurnFaucetSetEnv.SUPPORTED_REWARD_MODES
        (True, ['sparse', 'dense', 'normalized_dense', 'none'])
        >>> import gymnasium as gym
        >>> env = gym.make("TurnFaucetSet-v1", faucets="generated", split="test",
        ...                obs_mode="state", control_mode="pd_ee_delta_pose")  # doctest: +SKIP
        >>> from torchrl_drs.envs import ManiSkillEnv
        >>> env = ManiSkillEnv("TurnFaucetSet-v1", num_envs=2, control_mode="pd_ee_delta_pose",
        ...                    faucets="generated", split="train", max_episode_steps=100)  # doctest: +SKIP
    """

    SUPPORTED_REWARD_MODES = ["sparse", "dense", "normalized_dense", "none"]

    def __init__(
        self,
        *args: Any,
        faucets: str = "generated",
        split: str = "train",
        model_ids: list[str] | None = None,
        faucet_cache: str | None = None,
        robot_uids: str = "panda",
        robot_init_qpos_noise: float = 0.02,
        reconfiguration_freq: int | None = None,
        num_envs: int = 1,
        **kwargs: Any,
    ) -> None:
        table, self.urdf_paths = faucet_set(faucets, split, cache=faucet_cache)
        table = select_models(table, model_ids, f"{faucets!r} {split} faucet set")
        # TurnFaucetEnv.__init__ reads ManiSkill's own table; its other lines follow.
        self.robot_init_qpos_noise = robot_init_qpos_noise
        self.train_info = table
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
        info = self.train_info[model_id]
        return partnet_builder(
            self.scene, self.urdf_paths[model_id], info["scale"], info.get("density", 8e3)
        )

    def _load_scene(self, options: dict) -> None:
        # TurnFaucetEnv._load_scene with the builder above and, for generated
        # faucets, each design's own handle friction and damping (ManiSkill: 0.1, 2.0).
        self.scene_builder = TableSceneBuilder(
            self, robot_init_qpos_noise=self.robot_init_qpos_noise
        )
        self.scene_builder.build()
        model_ids = self._batched_episode_rng.choice(self.all_model_ids)
        switch_link_ids = self._batched_episode_rng.randint(0, 2**31)
        self._faucets, self._target_switch_links, self.model_offsets = [], [], []
        self.model_ids_loaded = [str(m) for m in model_ids]
        tips = []
        for i, model_id in enumerate(self.model_ids_loaded):
            info = self.train_info[model_id]
            builder = self._builder(model_id)
            builder.set_scene_idxs(scene_idxs=[i])
            builder.initial_pose = sapien.Pose(p=[0, 0, info["offset"][2]])
            faucet = builder.build(name=f"{model_id}-{i}")
            self.remove_from_state_dict_registry(faucet)
            for joint in faucet.active_joints:
                joint.set_friction(1.0)
                joint.set_drive_properties(0, 10.0)
            self.model_offsets.append(info["offset"])
            self._faucets.append(faucet)
            names = [s[0] for s in info["semantics"] if s[2] == "switch"]
            switch_link = faucet.links_map[names[switch_link_ids[i] % len(names)]]
            self._target_switch_links.append(switch_link)
            design = info.get("design", {})
            switch_link.joint.set_friction(design.get("friction", 0.1))
            switch_link.joint.set_drive_properties(0.0, design.get("damping", 2.0))
            tips.append(handle_tip(design) if design else (0.0, 0.0, 0.0))
        self.faucet = Articulation.merge(self._faucets, name="faucet")
        self.add_to_state_dict_registry(self.faucet)
        self.target_switch_link = Link.merge(self._target_switch_links, name="switch")
        self.model_offsets = common.to_tensor(self.model_offsets, device=self.device)
        self.model_offsets[:, 2] += 0.01  # small clearance
        self.handle_tips_local = common.to_tensor(tips, device=self.device).float()
        qlimits = self.target_switch_link.joint.get_limits()
        qmin, qmax = qlimits[:, 0], qlimits[:, 1]
        self.init_angle = qmin
        self.init_angle[torch.isinf(qmin)] = 0
        self.target_angle = qmin + (qmax - qmin) * 0.9
        self.target_angle[torch.isinf(qmax)] = torch.pi / 2
        self.target_angle_diff = self.target_angle - self.init_angle
        self.target_joint_axis = torch.zeros((self.num_envs, 3), device=self.device)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict) -> None:
        # TurnFaucetEnv._initialize_episode indexed by env_idx: ManiSkill 3.0.1's writes
        # model_offsets[:, 2] (every scene) into a [len(env_idx)] batch and replaces
        # target_link_pos for every scene, so a partial reset of a GPU env (one env, many
        # scenes) crashes there. Same draws in the same order, so CPU episodes are unchanged.
        with torch.device(self.device):
            self.scene_builder.initialize(env_idx)
            b = len(env_idx)
            p = torch.zeros((b, 3))
            p[:, :2] = randomization.uniform(-0.05, 0.05, size=(b, 2))
            p[:, 2] = self.model_offsets[env_idx, 2]
            q = randomization.random_quaternions(
                n=b, lock_x=True, lock_y=True, bounds=(-torch.pi / 12, torch.pi / 12)
            )
            self.faucet.set_pose(Pose.create_from_pq(p, q))
            if self.gpu_sim_enabled:  # apply the poses, update the link poses
                self.scene._gpu_apply_all()
                self.scene.px.gpu_update_articulation_kinematics()
                self.scene.px.step()
                self.scene._gpu_fetch_all()
            cmass = (self.target_switch_link.pose * self.target_switch_link.cmass_local_pose).p
            old = getattr(self, "target_link_pos", None)
            if old is None or old.shape != cmass.shape:
                self.target_link_pos = cmass.clone()
            else:
                self.target_link_pos[env_idx] = cmass[env_idx]
            joint_pose = self.target_switch_link.joint.get_global_pose().to_transformation_matrix()
            self.target_joint_axis[env_idx] = joint_pose[env_idx, :3, 0]

    @property
    def handle_pos(self) -> torch.Tensor:
        """The target handle's centre of mass now (ManiSkill's target_link_pos is at reset)."""
        link = self.target_switch_link
        return (link.pose * link.cmass_local_pose).p

    def evaluate(self) -> dict[str, torch.Tensor]:
        info = super().evaluate()
        speed = self.target_switch_link.joint.qvel
        info["handle_speed"] = speed
        info["handle_moving"] = speed > MOVING_SPEED
        return info

    def _get_obs_extra(self, info: dict) -> dict[str, torch.Tensor]:
        obs = super()._get_obs_extra(info)
        obs.update(
            handle_pos=self.handle_pos,
            left_finger_pos=self.agent.finger1_link.pose.p,
            right_finger_pos=self.agent.finger2_link.pose.p,
        )
        if "state" in self.obs_mode:
            obs["handle_speed"] = info["handle_speed"]
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict) -> torch.Tensor:
        """Our comparator (ManiSkill's TurnFaucet has none), in ManiSkill's style.

        reach the handle (``1 - tanh(5 d)``, d = gripper-to-handle distance) + turn it
        (2 x the fraction of the way to the target angle) + stay smooth (0.5 x
        ``1 - tanh(|arm joint speeds|)`` once turning); success = 4.
        """
        d = torch.linalg.norm(self.handle_pos - self.agent.tcp.pose.p, dim=-1)
        progress = ((self.current_angle - self.init_angle) / self.target_angle_diff).clamp(0, 1)
        smooth = 1 - torch.tanh(torch.linalg.norm(self.agent.robot.get_qvel()[..., :-2], dim=-1))
        reward = (1 - torch.tanh(5 * d)) + 2 * progress + 0.5 * smooth * (progress > 0)
        return torch.where(info["success"], torch.full_like(reward, 4.0), reward)

    def compute_normalized_dense_reward(
        self, obs: Any, action: torch.Tensor, info: dict
    ) -> torch.Tensor:
        return self.compute_dense_reward(obs, action, info) / 4.0


def turn_by_force(base: Any, stiffness: float = 20.0, damping: float = 2.0) -> None:
    """Drives the target handle towards just past its target angle (a test/debug aid).

    Examples:
        >>> import gymnasium as gym
        >>> env = gym.make(ENV_ID, num_envs=1)  # doctest: +SKIP
        >>> turn_by_force(env.unwrapped)  # doctest: +SKIP
    """
    joint = base.target_switch_link.joint
    joint.set_drive_properties(stiffness, damping)
    joint.set_drive_target(base.target_angle + 0.1 * base.target_angle_diff)


def scripted_action(base: Any, phase: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
    """One step of a push-the-handle state machine in ``pd_ee_delta_pose`` (CPU env, 1 scene).

    Reads privileged state, as a demonstrator may: the handle's pushing point (from the
    design, generated faucets only), the joint axis, pivot and stem. Phases: 0 back off
    towards the robot, 1 rise to a safe height, 2 fly over the approach point (beside
    the handle's plane, on its stem's side), 3 descend to it, 4 slide in
    behind the bar, 5 push along the direction the point moves as the angle grows
    (gripper closed, orientation kept). Losing the handle sends it back to phase 1.

    Returns:
        the action ``[1, 7]`` and the next phase.

    Examples:
        >>> import gymnasium as gym
        >>> env = gym.make(ENV_ID, num_envs=1, control_mode="pd_ee_delta_pose")  # doctest: +SKIP
        >>> _ = env.reset(seed=0)  # doctest: +SKIP
        >>> action, phase = scripted_action(env.unwrapped, np.asarray(0))  # doctest: +SKIP
    """
    from mani_skill.utils.structs.pose import Pose

    link = base.target_switch_link
    tcp = base.agent.tcp.pose.p[0]
    tip = (link.pose * Pose.create_from_pq(p=base.handle_tips_local)).p[0]
    axis = base.target_joint_axis[0]
    tangent = torch.linalg.cross(axis, tip - link.pose.p[0])
    tangent = tangent / tangent.norm().clamp_min(1e-6)
    stem = link.pose.to_transformation_matrix()[0, :3, 2]  # the handle's free side
    # behind the bar, a little below its centre line so that the fingers do not ride up on it
    contact = tip - 0.035 * tangent - 0.012 * stem
    approach = contact + 0.08 * stem
    safe_z = 0.38
    p = int(phase)
    target = tcp
    if p == 0:
        target = torch.stack([tcp.new_tensor(-0.2), tcp[1], tcp[2]])
        if tcp[0] < -0.15:
            p = 1
    if p == 1:
        target = torch.stack([tcp[0], tcp[1], tcp.new_tensor(safe_z)])
        if tcp[2] > safe_z - 0.02:
            p = 2
    if p == 2:
        target = torch.stack([approach[0], approach[1], tcp.new_tensor(safe_z)])
        if (target - tcp)[:2].norm() < 0.015:
            p = 3
    if p == 3:
        target = approach
        if (target - tcp).norm() < 0.015:
            p = 4
    if p == 4:
        target = contact
        if (target - tcp).norm() < 0.015:
            p = 5
    if p == 5:
        target = contact + 0.05 * tangent
        if (contact - tcp).norm() > 0.07:  # lost the handle: go round again
            p = 1
    delta = ((target - tcp) / 0.1).clamp(-1, 1)
    action = torch.cat([delta, torch.zeros(3), torch.tensor([-1.0])]).reshape(1, 7).float()
    return action, np.asarray(p)


#: The family, declared once: configs, ``drs-demos``, the trainer's checks and the tests
#: read it (see :class:`~torchrl_drs.envs.family.TaskFamily`).
FAMILY = register_family(
    TaskFamily(
        name="turn_faucet",
        indicators={"moving": "handle_moving"},
        success_key="success",
        horizon=100,
        env_id=ENV_ID,
        control_mode="pd_ee_delta_pose",
        asset_option="faucets",
        asset_choices=FAUCET_CHOICES,
        scripted_policy=scripted_action,
        demo_assets=("generated",),  # the script reads each generated design's handle
        demo_count=100,
        demo_attempts=(6, 20),
        description="turn a faucet handle past its target angle (generated / PartNet-Mobility faucets); Panda",
    )
)
