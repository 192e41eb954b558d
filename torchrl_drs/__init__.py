"""torchrl-drs: DrS (Dense reward learning from Stages, ICLR 2024) as TorchRL components.

Examples:
    >>> import torchrl_drs
    >>> sorted(torchrl_drs.FORMULATIONS)
    ['drs', 'gail_stages', 'semi_sparse', 'sparse_stages', 'stage_offset', 'sum_tanh']
"""

from torchrl_drs.artifact import (
    REWARD_FORMAT,
    RewardCompatibilityError,
    check_compatible,
    import_reference_checkpoint,
    load_reward,
    save_reward,
)
from torchrl_drs.buffers import StageBuffers, proportional_counts
from torchrl_drs.demos import UnsafePickleError, load_reference_demos
from torchrl_drs.early_stop import HeadEarlyStop
from torchrl_drs.envs.family import register_resolver as _register_resolver
from torchrl_drs.gail import GAILDiscriminator, GAILStageRewardTransform
from torchrl_drs.modules import StageDiscriminator
from torchrl_drs.objectives import DiscriminatorLoss
from torchrl_drs.reward import FORMULATIONS, StageRewardTransform, stage_reward
from torchrl_drs.stages import StageIndicatorTransform, monotone_indicators, stage_index

__version__ = "0.1.0"

_register_resolver()  # ${family:<field>} in the task configs

__all__ = [
    "FORMULATIONS",
    "REWARD_FORMAT",
    "DiscriminatorLoss",
    "GAILDiscriminator",
    "GAILStageRewardTransform",
    "HeadEarlyStop",
    "RewardCompatibilityError",
    "StageBuffers",
    "StageDiscriminator",
    "StageIndicatorTransform",
    "StageRewardTransform",
    "UnsafePickleError",
    "check_compatible",
    "import_reference_checkpoint",
    "load_reference_demos",
    "load_reward",
    "monotone_indicators",
    "proportional_counts",
    "save_reward",
    "stage_index",
    "stage_reward",
]
