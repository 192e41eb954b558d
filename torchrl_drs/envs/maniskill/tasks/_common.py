"""What our ManiSkill task subclasses share (imported after ManiSkill by their modules).

:class:`~torchrl_drs.envs.maniskill.tasks.pick_place.PickSingleObjectEnv`,
:class:`~torchrl_drs.envs.maniskill.tasks.turn_faucet.TurnFaucetSetEnv` and
:class:`~torchrl_drs.envs.maniskill.tasks.open_cabinet_door.OpenCabinetDoorSetEnv` replace their
ManiSkill parent's ``__init__`` (which reads ManiSkill's own model table) and then
initialise as it does; the last two also load PartNet-Mobility-layout URDFs from a
chosen folder instead of ManiSkill's.
"""

from __future__ import annotations

from typing import Any


def init_base_env(
    env: Any,
    args: tuple[Any, ...],
    kwargs: dict[str, Any],
    *,
    robot_uids: str,
    reconfiguration_freq: int | None,
    num_envs: int,
) -> None:
    """``BaseEnv.__init__`` with the ManiSkill task's own reconfiguration default.

    ManiSkill's PickSingleYCB and TurnFaucet reconfigure (load a new model) on every
    reset with one scene and never with several, unless told otherwise.
    """
    from mani_skill.envs.sapien_env import BaseEnv

    if reconfiguration_freq is None:
        reconfiguration_freq = 1 if num_envs == 1 else 0
    BaseEnv.__init__(
        env,
        *args,
        robot_uids=robot_uids,
        reconfiguration_freq=reconfiguration_freq,
        num_envs=num_envs,
        **kwargs,
    )


def select_models(table: dict[str, Any], model_ids: list[str] | None, what: str) -> dict[str, Any]:
    """The entries of ``table`` named by ``model_ids`` (None: all), or a clear error.

    Examples:
        >>> select_models({"a": 1, "b": 2}, ["b"], "toy set")
        {'b': 2}
    """
    if model_ids is None:
        return table
    unknown = [m for m in model_ids if m not in table]
    if unknown:
        raise ValueError(
            f"model_ids: {unknown[:5]} are not in the {what} ({len(table)} models, "
            f"e.g. {list(table)[:3]})."
        )
    return {m: table[m] for m in model_ids}


def partnet_builder(scene: Any, urdf: Any, scale: float, density: float | None = None) -> Any:
    """ManiSkill's ``get_partnet_mobility_builder``, reading a given URDF path.

    ManiSkill's reads its own asset folder; ours may be a generated set's.
    """
    from mani_skill.utils import sapien_utils

    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    loader.scale = scale
    loader.load_multiple_collisions_from_file = True
    config: dict[str, Any] = dict(
        material=dict(static_friction=1, dynamic_friction=1, restitution=0)
    )
    if density is not None:
        config["density"] = density
    sapien_utils.apply_urdf_config(loader, sapien_utils.parse_urdf_config(config))
    return loader.parse(str(urdf))["articulation_builders"][0]
