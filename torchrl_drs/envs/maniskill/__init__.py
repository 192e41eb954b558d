"""ManiSkill3 as TorchRL envs: the batched adapter, software Vulkan, episode videos.

``tasks`` holds one module per ManiSkill task family (its env class, registered with
ManiSkill, its stage design and its scripted demonstrator); ``assets`` the generated
model sets those tasks load, written in ManiSkill's own asset layouts. Importing this
package imports neither ManiSkill nor SAPIEN.
"""

from torchrl_drs.envs.maniskill.env import (
    REWARD_MODES,
    SIM_BACKENDS,
    ManiSkillEnv,
    MissingAssetError,
)

__all__ = ["REWARD_MODES", "SIM_BACKENDS", "ManiSkillEnv", "MissingAssetError"]
