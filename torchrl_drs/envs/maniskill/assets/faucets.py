"""Generated articulated faucets for the turn-faucet family, in PartNet-Mobility's layout.

ManiSkill3's ``TurnFaucet-v1`` reads a model table (``info_faucet_train.json``: per
model ``bbox``, ``offset``, ``scale`` and ``semantics`` = ``[link, joint type, role]``,
the ``"switch"`` links being the handles to turn) and loads
``dataset/<id>/mobility_cvx.urdf``. :func:`generate_faucet_set` writes procedurally
generated faucets in exactly that layout: a fixed base (a column and a spout) and one
handle link on a revolute joint. URDF primitives (boxes, cylinders) are the geometry,
so there are no mesh files.

Designs vary the handle shape (``lever``, ``cross``, ``T``), its length, thickness
and height, the joint axis (vertical, horizontal, or tilted up to 30 degrees), the
joint range (60-180 degrees; the task's target is 90% of it), the handle's joint
friction and damping, the density, and the faucet's yaw on the table. The training
set (10 designs, seed 0) and the test set (50 designs, seed 1) come from disjoint
seeds. Every handle clears the base over its whole range (checked by the tests, which
turn every handle to its target by force).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_drs.envs.maniskill.assets._partnet_layout import box as _box
from torchrl_drs.envs.maniskill.assets._partnet_layout import cylinder as _cylinder
from torchrl_drs.envs.maniskill.assets._partnet_layout import write_partnet_set

__all__ = ["FAUCET_SETS", "INFO_FILE", "generate_faucet_set", "handle_tip"]

#: set name -> (default number of designs, seed)
FAUCET_SETS: dict[str, tuple[int, int]] = {"train": (10, 0), "test": (50, 1)}
INFO_FILE = "info_faucet_train.json"  # the file name ManiSkill's TurnFaucet reads
_VERSION = 3
STYLES = ("lever", "cross", "T")


def _design(rng: np.random.Generator, index: int) -> dict[str, Any]:
    style = STYLES[index % len(STYLES)]
    axis_kind = ("vertical", "horizontal", "tilted")[int(rng.integers(3))]
    tilt = {"vertical": 0.0, "horizontal": math.pi / 2, "tilted": float(rng.uniform(0.2, 0.52))}[
        axis_kind
    ]
    return {
        "style": style,
        "axis": axis_kind,
        "tilt": tilt,
        "column_height": float(rng.uniform(0.10, 0.18)),
        "column_radius": float(rng.uniform(0.025, 0.035)),
        "spout_length": float(rng.uniform(0.08, 0.14)),
        "handle_length": float(rng.uniform(0.06, 0.11)),
        "handle_thickness": float(rng.uniform(0.012, 0.02)),
        "handle_rise": float(rng.uniform(0.02, 0.04)),
        "range": float(rng.uniform(math.pi / 3, math.pi)),
        "friction": float(rng.uniform(0.05, 0.2)),
        "damping": float(rng.uniform(1.0, 4.0)),
        "density": float(rng.uniform(2000.0, 8000.0)),
        "yaw": float(rng.uniform(-math.pi / 4, math.pi / 4)),
        "x": float(rng.uniform(0.08, 0.14)),  # away from the robot, whose gripper starts near x=0
    }


def _urdf(name: str, d: dict[str, Any]) -> str:
    h, r = d["column_height"], d["column_radius"]
    # base: column + spout (towards -x, the robot's side, below the handle), rotated by yaw
    base = _cylinder(r, h, (0.0, 0.0, h / 2)) + _box(
        (d["spout_length"], 0.02, 0.02), (-d["spout_length"] / 2, 0.0, 0.75 * h)
    )
    L, t, rise = d["handle_length"], d["handle_thickness"], d["handle_rise"]
    # the handle, in the joint frame (joint axis = local z, tilted about local y): a stem
    # along the axis, then bars along local y (y is kept by the tilt, so a lever never
    # points into the column) and, for cross and T, along local x
    handle = _cylinder(0.6 * t, rise, (0.0, 0.0, rise / 2))
    if d["style"] == "lever":
        handle += _box((t, L, t), (0.0, L / 2, rise))
    elif d["style"] == "cross":
        handle += _box((t, L, t), (0.0, 0.0, rise)) + _box((L, t, t), (0.0, 0.0, rise))
    else:  # T: a crossbar at the end of a shorter lever
        handle += _box((t, 0.6 * L, t), (0.0, 0.3 * L, rise)) + _box(
            (0.6 * L, t, t), (0.0, 0.6 * L, rise)
        )
    # joint on top of the column; the handle frame's z (the stem) tilts towards the robot
    # (-x) by `tilt`; tilted axes turn about -z so that the lever rises as the angle grows
    joint_origin = f'<origin xyz="0 0 {h + 0.005:.5f}" rpy="0 {-d["tilt"]:.5f} 0"/>'
    axis = "0 0 1" if d["axis"] == "vertical" else "0 0 -1"
    return f"""<?xml version="1.0"?>
<robot name="{name}">
  <link name="root"/>
  <joint name="yaw" type="fixed"><parent link="root"/><child link="link_base"/>
    <origin xyz="{d["x"]:.5f} 0 0" rpy="0 0 {d["yaw"]:.5f}"/></joint>
  <link name="link_base">{base}</link>
  <joint name="joint_handle" type="revolute"><parent link="link_base"/><child link="link_handle"/>
    {joint_origin}<axis xyz="{axis}"/>
    <limit lower="0" upper="{d["range"]:.5f}" effort="100" velocity="10"/></joint>
  <link name="link_handle">{handle}</link>
</robot>
"""


def handle_tip(design: dict[str, Any]) -> tuple[float, float, float]:
    """A point near the end of the handle's main bar, in the handle link's frame (to push).

    Examples:
        >>> handle_tip({"style": "lever", "handle_length": 0.1, "handle_rise": 0.03})
        (0.0, 0.085, 0.03)
    """
    reach = {"lever": 0.85, "cross": 0.45, "T": 0.55}[design["style"]] * design["handle_length"]
    return (0.0, reach, design["handle_rise"])


def generate_faucet_set(
    split: str, n: int | None = None, seed: int | None = None, root: str | os.PathLike | None = None
) -> Path:
    """Writes (or finds in the cache) a generated faucet set; returns its folder.

    The folder holds ``info_faucet_train.json`` and ``dataset/<id>/mobility_cvx.urdf``
    (PartNet-Mobility's layout, as ManiSkill's TurnFaucet reads it); each table entry
    also has ``design`` (the generator's parameters, incl. the handle's joint
    ``friction`` and ``damping``).

    Args:
        split (str): ``"train"`` (10 designs, seed 0) or ``"test"`` (50, seed 1).
        n (int, optional): number of designs (default: the split's).
        seed (int, optional): generator seed (default: the split's).
        root (path, optional): parent folder (default: ``~/.cache/torchrl_drs/objects``).

    Examples:
        >>> import json, tempfile
        >>> folder = generate_faucet_set("train", n=2, root=tempfile.mkdtemp())
        >>> info = json.loads((folder / "info_faucet_train.json").read_text())
        >>> sorted(info), info["faucet-train-000"]["semantics"][0]
        (['faucet-train-000', 'faucet-train-001'], ['link_handle', 'hinge', 'switch'])
    """
    return write_partnet_set(
        "faucet", split, FAUCET_SETS, INFO_FILE, _VERSION, _model, n, seed, root
    )


def _model(rng: np.random.Generator, index: int, model_id: str) -> tuple[str, dict[str, Any]]:
    d = _design(rng, index)
    reach = d["column_radius"] + d["spout_length"] + d["handle_length"]
    height = d["column_height"] + d["handle_rise"] + d["handle_length"]
    entry = {
        "bbox": {"min": [d["x"] - reach, -reach, 0.0], "max": [d["x"] + reach, reach, height]},
        "offset": [0.0, 0.0, 0.0],
        "scale": 1.0,
        "semantics": [["link_handle", "hinge", "switch"], ["link_base", "static", "faucet_base"]],
        "density": d["density"],
        "design": d,
    }
    return _urdf(model_id, d), entry
