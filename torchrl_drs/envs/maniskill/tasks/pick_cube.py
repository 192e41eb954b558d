"""ManiSkill3's own ``PickCube-v1`` as a 3-stage DrS family (no env class of ours).

Stages: ``grasped`` (ManiSkill's ``is_grasped``), ``placed`` (``is_obj_placed``: the
cube within ManiSkill's goal threshold) and ManiSkill's ``success`` (placed and the
robot static). Panda, ``pd_ee_delta_pos``, horizon 100, state observations (42
features + the 2 indicator columns). One cube shape, so there is no test split: it
is the quick calibration task of the pick-and-place family, not a transfer benchmark.

Demos: the pick-and-place family's scripted grasp-and-place
(:func:`torchrl_drs.envs.maniskill.tasks.pick_place.scripted_action`, which grasps
PickCube's ``cube``), imported only when a demo is recorded, so this module stays light::

    drs-demos pick_cube --num 20 --out demos/pick_cube.h5

Examples:
    >>> from torchrl_drs.envs import get_family
    >>> get_family("pick_cube").info_keys
    ('is_grasped', 'is_obj_placed', 'success')
"""

from __future__ import annotations

from typing import Any

from torchrl_drs.envs.family import TaskFamily, register_family

__all__ = ["FAMILY", "scripted_action"]


def scripted_action(base: Any, phase: Any) -> Any:
    """The pick-and-place family's scripted grasp-and-place, on PickCube-v1's cube.

    See :func:`torchrl_drs.envs.maniskill.tasks.pick_place.scripted_action` (imported
    here, on first call: it imports ManiSkill).

    Examples:
        >>> FAMILY.scripted_policy is scripted_action  # what drs-demos pick_cube records
        True
        >>> FAMILY.make_demos(20, "demos/pick_cube.h5")  # doctest: +SKIP
        >>> import gymnasium as gym
        >>> import mani_skill.envs  # doctest: +SKIP
        >>> env = gym.make("PickCube-v1", obs_mode="state", control_mode="pd_ee_delta_pos")  # doctest: +SKIP
        >>> _ = env.reset(seed=0)  # doctest: +SKIP
        >>> action, phase = scripted_action(env.unwrapped, 0)  # one step, from phase 0  # doctest: +SKIP
        >>> action.shape  # doctest: +SKIP
        torch.Size([1, 4])
    """
    from torchrl_drs.envs.maniskill.tasks.pick_place import scripted_action as pick_place_action

    return pick_place_action(base, phase)


#: The family, declared once (see :class:`~torchrl_drs.envs.family.TaskFamily`).
FAMILY = register_family(
    TaskFamily(
        name="pick_cube",
        indicators={"grasped": "is_grasped", "placed": "is_obj_placed"},
        success_key="success",
        horizon=100,
        env_id="PickCube-v1",
        control_mode="pd_ee_delta_pos",
        split_option=None,  # PickCube-v1 takes no split keyword: one cube, training only
        splits={"train": "train"},
        scripted_policy=scripted_action,
        description="ManiSkill3's PickCube-v1: pick a cube, place it at a goal; Panda",
    )
)
