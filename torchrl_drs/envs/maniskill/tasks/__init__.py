"""ManiSkill3 task families, one module each (found by name by ``get_family``).

A module here declares its family's :class:`~torchrl_drs.envs.family.TaskFamily`
(``FAMILY``) and, where ManiSkill has no env for it, the env class itself at module
level, registered with ManiSkill's ``@register_env`` as ManiSkill's own tasks are.
Importing such a module imports ManiSkill (after setting up Vulkan); importing this
package does not.
"""
