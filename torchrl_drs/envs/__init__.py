"""Environments: ManiSkill3 tasks and the pure-torch appendix domains as TorchRL envs.

Laid out by kind:

- :mod:`torchrl_drs.envs.maniskill`: the ManiSkill3 adapter (:class:`ManiSkillEnv`), the
  software-Vulkan set-up and episode videos; ``maniskill.tasks`` holds one module per
  ManiSkill task family (env class, stage design, scripted demonstrator) and
  ``maniskill.assets`` the generated model sets (objects, faucets, cabinets) in
  ManiSkill's asset layouts.
- :mod:`torchrl_drs.envs.toy`: the fast pure-torch families (navigation, point
  pick-and-place) on a shared batched base.
- :mod:`torchrl_drs.envs.family`: :class:`TaskFamily` and the registry of families.

Importing this package does not import ManiSkill / SAPIEN (that happens when the
first :class:`ManiSkillEnv` is created, after
:func:`torchrl_drs.envs.maniskill.vulkan.ensure_vulkan_icd`). The module paths of the
flat layout before 0.2 (``torchrl_drs.envs.pick_place``, ``.vulkan``, ...) still import,
with a ``DeprecationWarning``, until the next release.

Examples:
    >>> from torchrl_drs.envs import get_family
    >>> get_family("navigation").env_target
    'torchrl_drs.envs.toy.navigation.NavigationEnv'
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

from torchrl_drs.envs.family import (
    TaskFamily,
    family_names,
    get_family,
    register_family,
)
from torchrl_drs.envs.maniskill import ManiSkillEnv, MissingAssetError
from torchrl_drs.envs.toy import NavigationEnv, PointPickPlaceEnv

__all__ = [
    "ManiSkillEnv",
    "MissingAssetError",
    "NavigationEnv",
    "PointPickPlaceEnv",
    "TaskFamily",
    "family_names",
    "get_family",
    "register_family",
]

#: Module paths of the flat layout (before 0.2) -> where they live now.
MOVED_MODULES: dict[str, str] = {
    f"{__name__}.{old}": f"{__name__}.{new}"
    for old, new in {
        "vulkan": "maniskill.vulkan",
        "video": "maniskill.video",
        "pick_place": "maniskill.tasks.pick_place",
        "turn_faucet": "maniskill.tasks.turn_faucet",
        "open_cabinet_door": "maniskill.tasks.open_cabinet_door",
        "objects": "maniskill.assets.objects",
        "faucets": "maniskill.assets.faucets",
        "cabinets": "maniskill.assets.cabinets",
        "navigation": "toy.navigation",
        "point_pick_place": "toy.point_pick_place",
    }.items()
}


class _MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old flat-layout module path as the module it moved to (one alias, one module).

    A meta-path finder rather than eager ``sys.modules`` aliases, because some targets
    import ManiSkill, which this package must not do on import.
    """

    def find_spec(self, fullname: str, path: object = None, target: object = None):  # noqa: ANN201
        if fullname not in MOVED_MODULES:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):  # noqa: ANN001, ANN201
        new = MOVED_MODULES[spec.name]
        warnings.warn(
            f"{spec.name} moved to {new}; the old path goes away in the next release.",
            DeprecationWarning,
            stacklevel=3,
        )
        return importlib.import_module(new)

    def exec_module(self, module) -> None:  # noqa: ANN001
        """Nothing to run: the module it returns is already imported."""


if not any(isinstance(f, _MovedModuleFinder) for f in sys.meta_path):
    sys.meta_path.append(_MovedModuleFinder())
