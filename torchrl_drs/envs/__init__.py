"""Environments: ManiSkill3 and the appendix domains as TorchRL envs.

Importing this package does not import ManiSkill / SAPIEN (that happens when the
first :class:`ManiSkillEnv` is created, after
:func:`torchrl_drs.envs.vulkan.ensure_vulkan_icd`).
"""

from torchrl_drs.envs.maniskill import ManiSkillEnv, MissingAssetError
from torchrl_drs.envs.navigation import NavigationEnv
from torchrl_drs.envs.point_pick_place import PointPickPlaceEnv

__all__ = ["ManiSkillEnv", "MissingAssetError", "NavigationEnv", "PointPickPlaceEnv"]
