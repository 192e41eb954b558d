"""The pick-and-place task family on ManiSkill3 (docs/method.md §7): one object, one goal.

The family's whole reward design, on one screen (what a user writes for DrS):

- stage 1, ``grasped``: ManiSkill's own grasp check (``agent.is_grasping``: both
  fingers touch the object with a contact force >= 0.5 N pointing into the object),
  info key ``is_grasped``;
- stage 2, ``placed``: the object's centre within 2.5 cm of the goal (ManiSkill's
  ``goal_thresh``), info key ``is_obj_placed``;
- success (stage 3): ManiSkill's own, placed and the robot static (joint speeds
  < 0.2 rad/s), info key ``success``; it terminates the episode.

Panda arm, ``pd_ee_delta_pos`` (delta end-effector position + gripper), horizon 100,
state observations. The human-engineered baseline (``reward=dense``) is ManiSkill's
own normalised dense reward of the same env.

:class:`PickSingleObjectEnv` is ManiSkill's ``PickSingleYCBEnv`` (its episode
initialisation, success, observations and dense reward, unchanged) with the object set
made a choice: ``objects="generated"`` (offline, :mod:`torchrl_drs.envs.maniskill.assets.objects`:
primitives for training, random convex shapes for test), ``"ycb"`` (ManiSkill's
downloaded YCB models: the 74 it deems graspable, for training), or ``"egad"`` (EGAD
meshes in ManiSkill2's ``mani_skill2_egad`` layout, when present: its train or eval
split).

Demos: ``FAMILY.make_demos`` rolls out :func:`scripted_action` (a state-machine grasp and
place in the family's own action space) and stores the successful episodes with
ManiSkill's ``RecordEpisode`` (``.h5`` + ``.json``); the trainer's ``demos=<file>.h5``
replays them into the training observation layout
(:func:`torchrl_drs.demos.load_maniskill_demos`).

    drs-demos pick_place --num 100 --out demos/pick_place_train.h5   # the command that makes them
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torchrl_drs.envs.family import TaskFamily, register_family
from torchrl_drs.envs.maniskill.vulkan import ensure_vulkan_icd

ensure_vulkan_icd()  # before SAPIEN / ManiSkill are imported (they create the Vulkan device)

import sapien
from mani_skill.envs.tasks.tabletop.pick_single_ycb import PickSingleYCBEnv
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.actor import Actor

from torchrl_drs.envs.maniskill.assets.objects import generate_object_set, load_object_set
from torchrl_drs.envs.maniskill.tasks._common import init_base_env

__all__ = [
    "ENV_ID",
    "YCB_TRAIN_IDS",
    "PickSingleObjectEnv",
    "FAMILY",
    "object_set",
    "scripted_action",
]

ENV_ID = "PickSingleObject-v1"
OBJECT_CHOICES = ("generated", "ycb", "egad", "generated_sized")
SPLITS = ("train", "test")

#: ManiSkill3's YCB pick set (``info_pick_v0.json``) less the 4 models ManiSkill itself
#: skips as not graspable (022_windex_bottle, 028_skillet_lid, 029_plate, 059_chain):
#: 74 models, the paper's training objects.
YCB_TRAIN_IDS: tuple[str, ...] = (
    *"002_master_chef_can 003_cracker_box 004_sugar_box 005_tomato_soup_can".split(),
    *"006_mustard_bottle 007_tuna_fish_can 008_pudding_box 009_gelatin_box".split(),
    *"010_potted_meat_can 011_banana 012_strawberry 013_apple 014_lemon 015_peach".split(),
    *"016_pear 017_orange 018_plum 019_pitcher_base 021_bleach_cleanser 024_bowl".split(),
    *"025_mug 026_sponge 030_fork 031_spoon 032_knife 033_spatula 035_power_drill".split(),
    *"036_wood_block 037_scissors 038_padlock 040_large_marker 042_adjustable_wrench".split(),
    *"043_phillips_screwdriver 044_flat_screwdriver 048_hammer 050_medium_clamp".split(),
    *"051_large_clamp 052_extra_large_clamp 053_mini_soccer_ball 054_softball".split(),
    *"055_baseball 056_tennis_ball 057_racquetball 058_golf_ball 061_foam_brick".split(),
    *"062_dice 063-a_marbles 063-b_marbles 065-a_cups 065-b_cups 065-c_cups".split(),
    *"065-d_cups 065-e_cups 065-f_cups 065-g_cups 065-h_cups 065-i_cups 065-j_cups".split(),
    *"070-a_colored_wood_blocks 070-b_colored_wood_blocks 071_nine_hole_peg_test".split(),
    *"072-a_toy_airplane 072-b_toy_airplane 072-c_toy_airplane 072-d_toy_airplane".split(),
    *"072-e_toy_airplane 073-a_lego_duplo 073-b_lego_duplo 073-c_lego_duplo".split(),
    *"073-d_lego_duplo 073-e_lego_duplo 073-f_lego_duplo 073-g_lego_duplo".split(),
    "077_rubiks_cube",
)


class ObjectSet:
    """Where an object set's models are: a model table and each model's two files.

    Examples:
        >>> import tempfile
        >>> objs = object_set("generated", "test", cache=tempfile.mkdtemp(), n=2)
        >>> objs.model_ids, objs.collision_file("convex-001").name
        (['convex-000', 'convex-001'], 'collision.ply')
    """

    def __init__(
        self, name: str, table: dict[str, dict[str, Any]], collision: str, visual: str, root: Path
    ) -> None:
        self.name, self.table, self.root = name, table, root
        self._collision, self._visual = collision, visual
        self.model_ids: list[str] = list(table)

    def collision_file(self, model_id: str) -> Path:
        return self.root / self._collision.format(id=model_id)

    def visual_file(self, model_id: str) -> Path:
        return self.root / self._visual.format(id=model_id)

    def select(self, model_ids: list[str] | None) -> ObjectSet:
        """The same set restricted to ``model_ids`` (every id must be in the set)."""
        if model_ids is None:
            return self
        unknown = [m for m in model_ids if m not in self.table]
        if unknown:
            raise ValueError(
                f"model_ids: {unknown[:5]} are not in the {self.name!r} object set at "
                f"{self.root} ({len(self.table)} models, e.g. {self.model_ids[:3]}). Fix: list "
                "ids of that set, or model_ids=null for all of them."
            )
        out = ObjectSet(
            self.name,
            {m: self.table[m] for m in model_ids},
            self._collision,
            self._visual,
            self.root,
        )
        return out


def _read_json(path: Path) -> dict[str, Any]:
    if path.suffix == ".gz":
        return json.loads(gzip.decompress(path.read_bytes()))
    return json.loads(path.read_text())


def object_set(
    objects: str, split: str, *, cache: str | None = None, n: int | None = None
) -> ObjectSet:
    """The object set ``objects`` (generated | ycb | egad | generated_sized) for ``split`` (train | test).

    ``generated`` is built here on first use (about a second, then cached): primitives
    for ``train``, random convex shapes for ``test``; ``generated_sized`` has the same
    training primitives and, for ``test``, the same convex shapes scaled to the
    primitives' heights and masses (a control that leaves only shape between the sets;
    :mod:`torchrl_drs.envs.maniskill.assets.objects`). ``ycb`` and ``egad`` need
    ManiSkill's downloaded assets (under ``$MS_ASSET_DIR/data/assets``); the error says
    how to get them. ``ycb`` has training objects only (all 74 are the paper's
    training set); test on ``egad`` or on the generated convex set.

    Examples:
        >>> import tempfile
        >>> len(object_set("generated", "train", cache=tempfile.mkdtemp(), n=8).model_ids)
        8
    """
    if objects not in OBJECT_CHOICES:
        raise ValueError(f"objects must be one of {list(OBJECT_CHOICES)}, got {objects!r}.")
    if split not in SPLITS:
        raise ValueError(f"split must be one of {list(SPLITS)}, got {split!r}.")
    if objects in ("generated", "generated_sized"):
        test_set = "convex" if objects == "generated" else "convex_sized"
        folder = generate_object_set(
            "primitives" if split == "train" else test_set, n=n, root=cache
        )
        return ObjectSet(
            f"{objects}-{split}",
            load_object_set(folder),
            "models/{id}/collision.ply",
            "models/{id}/textured.obj",
            folder,
        )
    from mani_skill import ASSET_DIR

    assets = Path(ASSET_DIR) / "assets"
    if objects == "ycb":
        if split == "test":
            raise ValueError(
                "objects='ycb' has no held-out test objects: the 74 graspable YCB models are "
                "all the paper's training set. Fix: objects=egad (the paper's test set, needs "
                "the EGAD meshes) or objects=generated (a generated convex test set)."
            )
        root = assets / "mani_skill2_ycb"
        info = root / "info_pick_v0.json"
        if not info.is_file():
            raise FileNotFoundError(
                f"objects='ycb' needs ManiSkill's YCB models, not found at {root}. Fix: "
                "`python -m mani_skill.utils.download_asset ycb` (needs network; MS_ASSET_DIR "
                "chooses the folder), or objects=generated to work offline."
            )
        table = _read_json(info)
        return ObjectSet(
            "ycb", table, "models/{id}/collision.ply", "models/{id}/textured.obj", root
        ).select([m for m in YCB_TRAIN_IDS if m in table] or None)
    # EGAD, ManiSkill2's layout: info_pick_{train,eval}_v1.json[.gz], egad_<split>_set[_coacd]/<id>.obj
    egad_split = "train" if split == "train" else "eval"
    root = assets / "mani_skill2_egad"
    candidates = [root / f"info_pick_{egad_split}_v1.json{ext}" for ext in ("", ".gz")]
    info = next((p for p in candidates if p.is_file()), None)
    if info is None:
        raise FileNotFoundError(
            f"objects='egad' needs the EGAD meshes in ManiSkill2's layout at {root} "
            f"(info_pick_{egad_split}_v1.json[.gz], egad_{egad_split}_set/<id>.obj, "
            f"egad_{egad_split}_set_coacd/<id>.obj). ManiSkill3 ships no EGAD env or download. "
            "Fix: copy ManiSkill2's mani_skill2_egad folder there, or objects=generated (our "
            "generated convex test set)."
        )
    return ObjectSet(
        f"egad-{egad_split}",
        _read_json(info),
        f"egad_{egad_split}_set_coacd/{{id}}.obj",
        f"egad_{egad_split}_set/{{id}}.obj",
        root,
    )


@register_env(ENV_ID, max_episode_steps=100)
class PickSingleObjectEnv(PickSingleYCBEnv):
    """ManiSkill's PickSingleYCB task on a chosen object set (see the module docs).

    Args (beyond ManiSkill's): ``objects`` (generated | ycb | egad), ``split``
    (train | test), ``model_ids`` (a subset of the set; None: all), ``object_cache``
    (where generated sets go), ``num_objects`` (size of a generated set). The robot
    defaults to ``panda`` (ManiSkill's YCB task defaults to the wrist-camera Panda,
    which renders a camera every step).

    Examples:
        >>> from mani_skill.utils.registration import REGISTERED_ENVS
        >>> REGISTERED_ENVS[ENV_ID].cls is PickSingleObjectEnv, REGISTERED_ENVS[ENV_ID].max_episode_steps
        (True, 100)
        >>> import gymnasium as gym
        >>> env = gym.make("PickSingleObject-v1", objects="generated", split="test", num_objects=8,
        ...                obs_mode="state", control_mode="pd_ee_delta_pos")  # doctest: +SKIP
        >>> from torchrl_drs.envs import ManiSkillEnv
        >>> env = ManiSkillEnv("PickSingleObject-v1", num_envs=2, control_mode="pd_ee_delta_pos",
        ...                    objects="generated", split="train", max_episode_steps=100)  # doctest: +SKIP
    """

    def __init__(
        self,
        *args: Any,
        objects: str = "generated",
        split: str = "train",
        model_ids: list[str] | None = None,
        object_cache: str | None = None,
        num_objects: int | None = None,
        robot_uids: str = "panda",
        robot_init_qpos_noise: float = 0.02,
        num_envs: int = 1,
        reconfiguration_freq: int | None = None,
        **kwargs: Any,
    ) -> None:
        self.object_set = object_set(objects, split, cache=object_cache, n=num_objects).select(
            None if model_ids is None else list(model_ids)
        )
        # PickSingleYCBEnv.__init__ reads the YCB table from ManiSkill's asset folder,
        # which need not exist here; its other three lines are repeated instead.
        self.robot_init_qpos_noise = robot_init_qpos_noise
        self.model_id = None
        self.all_model_ids = np.array(self.object_set.model_ids)
        init_base_env(
            self,
            args,
            kwargs,
            robot_uids=robot_uids,
            reconfiguration_freq=reconfiguration_freq,
            num_envs=num_envs,
        )

    def _builder(self, model_id: str) -> Any:
        # ManiSkill's get_ycb_builder, reading from this object set's folder.
        meta = self.object_set.table[model_id]
        scale = [meta.get("scales", [1.0])[0]] * 3
        builder = self.scene.create_actor_builder()
        builder.add_multiple_convex_collisions_from_file(
            filename=str(self.object_set.collision_file(model_id)),
            scale=scale,
            density=meta.get("density", 1000),
        )
        builder.add_visual_from_file(
            filename=str(self.object_set.visual_file(model_id)), scale=scale
        )
        return builder

    def _load_scene(self, options: dict) -> None:
        # PickSingleYCBEnv._load_scene with the object builder above.
        from mani_skill.utils.scene_builder.table import TableSceneBuilder

        self.table_scene = TableSceneBuilder(
            env=self, robot_init_qpos_noise=self.robot_init_qpos_noise
        )
        self.table_scene.build()
        model_ids = self._batched_episode_rng.choice(self.all_model_ids, replace=True)
        self._objs: list[Actor] = []
        for i, model_id in enumerate(model_ids):
            builder = self._builder(str(model_id))
            builder.initial_pose = sapien.Pose(p=[0, 0, 0])
            builder.set_scene_idxs([i])
            self._objs.append(builder.build(name=f"{model_id}-{i}"))
            self.remove_from_state_dict_registry(self._objs[-1])
        self.model_ids_loaded = [str(m) for m in model_ids]
        self.obj = Actor.merge(self._objs, name="object")
        self.add_to_state_dict_registry(self.obj)
        self.goal_site = actors.build_sphere(
            self.scene,
            radius=self.goal_thresh,
            color=[0, 1, 0, 1],
            name="goal_site",
            body_type="kinematic",
            add_collision=False,
            initial_pose=sapien.Pose(),
        )
        self._hidden_objects.append(self.goal_site)


# ----------------------------------------------------------------------------- demos
def scripted_action(base: Any, phase: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
    """One step of a grasp-and-place state machine in ``pd_ee_delta_pos`` (CPU env, 1 scene).

    Phases: 0 move above the object, 1 descend, 2 close the gripper, 3 carry the object
    to the goal, 4 hold still there. ``base`` is the unwrapped ManiSkill env; it reads
    privileged state (object, goal and gripper positions), as a demonstrator may. The
    object is ``base.obj`` (:class:`PickSingleObjectEnv`, ManiSkill's PickSingleYCB), else
    ``base.cube`` (ManiSkill's PickCube-v1, the ``pick_cube`` family).

    Returns:
        the action ``[1, 4]`` and the next phase.

    Examples:
        >>> import gymnasium as gym
        >>> env = gym.make(ENV_ID, num_envs=1, control_mode="pd_ee_delta_pos", num_objects=4)  # doctest: +SKIP
    """
    target_obj = base.obj if hasattr(base, "obj") else base.cube
    tcp = base.agent.tcp.pose.p[0].numpy()
    obj = target_obj.pose.p[0].numpy()
    goal = base.goal_site.pose.p[0].numpy()
    grasped = bool(base.agent.is_grasping(target_obj)[0])
    p = int(phase)
    grip, target = 1.0, tcp
    if p >= 3 and not grasped:  # dropped it: start again
        p = 0
    if p == 0:
        target = obj + np.array([0.0, 0.0, 0.06])
        if np.linalg.norm((target - tcp)[:2]) < 0.01:
            p = 1
    if p == 1:
        target = obj + np.array([0.0, 0.0, 0.005])
        if np.linalg.norm(target - tcp) < 0.008:
            p, base._drs_close = 2, 0
    if p == 2:
        target, grip = tcp, -1.0
        base._drs_close = getattr(base, "_drs_close", 0) + 1
        if grasped and base._drs_close >= 4:
            p = 3
        elif base._drs_close > 12:
            p = 0
    if p == 3:
        grip = -1.0
        target = tcp + (goal - obj)
        if np.linalg.norm(goal - obj) < 0.008:
            p = 4
    if p == 4:
        grip, target = -1.0, tcp + 0.5 * (goal - obj)
    delta = np.clip((target - tcp) / 0.1 * (1.0 if p < 4 else 0.5), -1.0, 1.0)
    action = torch.tensor([[*delta, grip]], dtype=torch.float32)
    return action, np.asarray(p)


#: The family, declared once: configs, ``drs-demos``, the trainer's checks and the tests
#: read it (see :class:`~torchrl_drs.envs.family.TaskFamily`).
FAMILY = register_family(
    TaskFamily(
        name="pick_place",
        indicators={"grasped": "is_grasped", "placed": "is_obj_placed"},
        success_key="success",
        horizon=100,
        env_id=ENV_ID,
        control_mode="pd_ee_delta_pos",
        asset_option="objects",
        asset_choices=OBJECT_CHOICES,
        scripted_policy=scripted_action,
        demo_count=100,
        demo_attempts=(3, 10),
        description="pick one object (generated primitives / YCB) and place it at a goal; Panda",
    )
)
