"""The pure-torch families of the paper's appendix: fast, batched, no simulator.

One module per family (navigation, point pick-and-place), on the shared batched base
:class:`~torchrl_drs.envs.toy._torch_env.BatchedTorchEnv`.
"""

from torchrl_drs.envs.toy.navigation import NavigationEnv
from torchrl_drs.envs.toy.point_pick_place import PointPickPlaceEnv

__all__ = ["NavigationEnv", "PointPickPlaceEnv"]
