"""Generated cabinets with revolute doors for the open-cabinet-door family, in PartNet-Mobility's layout.

ManiSkill3's ``OpenCabinetDoor-v1`` reads a model table
(``info_cabinet_door_train.json``: per model ``num_target_links`` and ``scale``) and
loads ``dataset/<id>/mobility_cvx.urdf``, whose revolute links are the doors to open.
:func:`generate_cabinet_set` writes procedurally generated cabinets in that layout:
a fixed hollow body (sides, back, top, bottom, a divider) standing on the floor, two
doors on revolute joints, and on each door a handle, a separate link on a fixed
joint (so that "the fingers touch the handle" is a contact query between two links).
URDF primitives (boxes, cylinders) are the geometry: no mesh files.

The cabinet's front faces ``-x`` (ManiSkill places the robot on that side). Designs
vary the layout (``double``: two doors side by side, hinged on the outer edges;
``stacked``: one door above the other, each hinged left or right), the body's size
and height above the floor, the doors' opening range (70-110 degrees; the task's
target is 90% of it), joint friction and damping, and each handle's style (``bar``:
two posts; ``knob_lever``: one post and a cantilevered lever), orientation
(vertical / horizontal), length, thickness, standoff and height on the door.
Training (2 cabinets = 4 doors, seed 0) and test (3 cabinets = 6 doors, seed 1) come
from disjoint seeds: the reference implementation's 4 / 6 PartNet-Mobility doors.
Single-door cabinets are never generated (the spec removes them: such a door can be
kicked open from the side).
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

__all__ = ["CABINET_SETS", "INFO_FILE", "generate_cabinet_set"]

#: set name -> (default number of cabinets, seed); every cabinet has two doors
CABINET_SETS: dict[str, tuple[int, int]] = {"train": (2, 0), "test": (3, 1)}
INFO_FILE = "info_cabinet_door_train.json"  # the file name ManiSkill's OpenCabinetDoor reads
_VERSION = 1
WALL = 0.02  # body panel thickness (m)
GAP = 0.004  # between doors, and between a door and the body


def _door(rng: np.random.Generator, k: int, hinge: str, w: float, h: float, centre: tuple) -> dict:
    style = ("bar", "knob_lever")[int(rng.integers(2))]
    orientation = ("vertical", "horizontal")[int(rng.integers(2))]
    length = float(rng.uniform(0.08, 0.18))
    if orientation == "horizontal":
        length = min(length, 0.6 * w)
    inset = float(rng.uniform(0.04, 0.07)) + (length / 2 if orientation == "horizontal" else 0.0)
    return {
        "link": f"link_door{k}",
        "handle_link": f"link_handle{k}",
        "hinge": hinge,  # "left" (+y, the robot's left) or "right" (-y)
        "width": w,
        "height": h,
        "centre": list(centre),  # the closed door's centre (y, z) in the cabinet frame
        "thickness": float(rng.uniform(0.015, 0.025)),
        "range": float(rng.uniform(math.radians(70), math.radians(110))),
        "friction": float(rng.uniform(0.0, 0.04)),  # PhysX: x the joint's constraint force
        "damping": float(rng.uniform(0.5, 3.0)),
        "handle": {
            "style": style,
            "orientation": orientation,
            "length": length,
            "radius": float(rng.uniform(0.006, 0.011)),
            "standoff": float(rng.uniform(0.035, 0.05)),
            "inset": inset,  # handle centre from the door's free edge
            "height": float(rng.uniform(0.35, 0.65)),  # fraction of the door's height
        },
    }


def _design(rng: np.random.Generator, index: int) -> dict[str, Any]:
    layout = ("double", "stacked")[index % 2]
    width = float(rng.uniform(0.6, 0.95) if layout == "double" else rng.uniform(0.4, 0.65))
    depth = float(rng.uniform(0.35, 0.5))
    height = float(rng.uniform(0.55, 0.9))
    base = float(rng.uniform(0.15, 0.35))  # the body's bottom above the floor
    inner_w, inner_h = width - 2 * WALL, height - 2 * WALL
    if layout == "double":
        w = inner_w / 2 - 1.5 * GAP
        zc = base + height / 2
        doors = [
            _door(rng, 0, "left", w, inner_h - 2 * GAP, (inner_w / 4, zc)),
            _door(rng, 1, "right", w, inner_h - 2 * GAP, (-inner_w / 4, zc)),
        ]
    else:
        h = inner_h / 2 - 1.5 * GAP
        hinges = ["left" if rng.random() < 0.5 else "right" for _ in range(2)]
        doors = [
            _door(rng, 0, hinges[0], inner_w - 2 * GAP, h, (0.0, base + WALL + inner_h * 0.75)),
            _door(rng, 1, hinges[1], inner_w - 2 * GAP, h, (0.0, base + WALL + inner_h * 0.25)),
        ]
    return {
        "layout": layout,
        "width": width,
        "depth": depth,
        "height": height,
        "base": base,
        "density": float(rng.uniform(500.0, 900.0)),
        "doors": doors,
    }


def handle_centre(door: dict[str, Any]) -> tuple[float, float, float]:
    """The handle bar's centre in its door's link frame (the hinge line, at the door's front face).

    Examples:
        >>> d = {"hinge": "left", "width": 0.4, "height": 0.6,
        ...      "handle": {"standoff": 0.04, "inset": 0.05, "height": 0.5}}
        >>> tuple(round(v, 3) for v in handle_centre(d))
        (-0.04, -0.35, 0.0)
    """
    hd = door["handle"]
    sign = -1.0 if door["hinge"] == "left" else 1.0  # the door extends away from its hinge
    y = sign * (door["width"] - hd["inset"])
    z = (hd["height"] - 0.5) * door["height"]
    return (-hd["standoff"], y, z)


def _handle_geometry(hd: dict[str, Any]) -> str:
    # in the handle link's frame: origin at the bar's centre, the door's face at x = +standoff
    L, r, s = hd["length"], hd["radius"], hd["standoff"]
    along = (0.0, 0.0, 0.0) if hd["orientation"] == "vertical" else (math.pi / 2, 0.0, 0.0)
    bar = _cylinder(r, L, (0.0, 0.0, 0.0), along)

    def post(offset: float) -> str:
        xyz = (s / 2, 0.0, offset) if hd["orientation"] == "vertical" else (s / 2, offset, 0.0)
        return _cylinder(0.8 * r, s, xyz, (0.0, math.pi / 2, 0.0))

    if hd["style"] == "bar":
        return bar + post(L / 2 - 1.5 * r) + post(-(L / 2 - 1.5 * r))
    return bar + post(L / 2 - 1.5 * r)  # knob_lever: one post at one end, the lever free


def _urdf(name: str, d: dict[str, Any]) -> str:
    W, D, H, z0 = d["width"], d["depth"], d["height"], d["base"]
    front = -D / 2
    body = (
        _box((WALL, W, H), (D / 2 - WALL / 2, 0.0, z0 + H / 2))  # back
        + _box((D, WALL, H + z0), (0.0, W / 2 - WALL / 2, (H + z0) / 2))  # sides, to the floor
        + _box((D, WALL, H + z0), (0.0, -(W / 2 - WALL / 2), (H + z0) / 2))
        + _box((D, W, WALL), (0.0, 0.0, z0 + H - WALL / 2))  # top
        + _box((D, W, WALL), (0.0, 0.0, z0 + WALL / 2))  # bottom
    )
    if d["layout"] == "double":
        body += _box((D - WALL, WALL, H - 2 * WALL), (WALL / 2, 0.0, z0 + H / 2))
    else:
        body += _box((D - WALL, W - 2 * WALL, WALL), (WALL / 2, 0.0, z0 + H / 2))
    parts = [f'  <link name="link_body">{body}</link>']
    for door in d["doors"]:
        t, w, h = door["thickness"], door["width"], door["height"]
        sign = -1.0 if door["hinge"] == "left" else 1.0
        hinge_y = door["centre"][0] - sign * w / 2
        # the door link's frame: on the hinge line, at the door's front face (x = 0)
        panel = _box((t, w, h), (t / 2, sign * w / 2, 0.0))
        axis = "0 0 -1" if door["hinge"] == "left" else "0 0 1"  # both swing out, towards -x
        hx, hy, hz = handle_centre(door)
        parts.append(
            f'  <joint name="joint_{door["link"][5:]}" type="revolute">'
            f'<parent link="link_body"/><child link="{door["link"]}"/>'
            f'<origin xyz="{front - t:.5f} {hinge_y:.5f} {door["centre"][1]:.5f}" rpy="0 0 0"/>'
            f'<axis xyz="{axis}"/><limit lower="0" upper="{door["range"]:.5f}" effort="100" '
            f'velocity="10"/></joint>\n  <link name="{door["link"]}">{panel}</link>\n'
            f'  <joint name="joint_{door["handle_link"][5:]}" type="fixed">'
            f'<parent link="{door["link"]}"/><child link="{door["handle_link"]}"/>'
            f'<origin xyz="{hx:.5f} {hy:.5f} {hz:.5f}" rpy="0 0 0"/></joint>\n'
            f'  <link name="{door["handle_link"]}">{_handle_geometry(door["handle"])}</link>'
        )
    joined = "\n".join(parts)
    return f"""<?xml version="1.0"?>
<robot name="{name}">
  <link name="root"/>
  <joint name="body" type="fixed"><parent link="root"/><child link="link_body"/>
    <origin xyz="0 0 0" rpy="0 0 0"/></joint>
{joined}
</robot>
"""


def generate_cabinet_set(
    split: str, n: int | None = None, seed: int | None = None, root: str | os.PathLike | None = None
) -> Path:
    """Writes (or finds in the cache) a generated cabinet set; returns its folder.

    The folder holds ``info_cabinet_door_train.json`` and
    ``dataset/<id>/mobility_cvx.urdf`` (PartNet-Mobility's layout, as ManiSkill's
    OpenCabinetDoor reads it); each table entry also has ``density`` and ``design``
    (the generator's parameters: per door its link, handle link, hinge side, range,
    friction, damping and handle).

    Args:
        split (str): ``"train"`` (2 cabinets = 4 doors, seed 0) or ``"test"`` (3 = 6 doors, seed 1).
        n (int, optional): number of cabinets (default: the split's).
        seed (int, optional): generator seed (default: the split's).
        root (path, optional): parent folder (default: ``~/.cache/torchrl_drs/objects``).

    Examples:
        >>> import json, tempfile
        >>> folder = generate_cabinet_set("train", root=tempfile.mkdtemp())
        >>> info = json.loads((folder / "info_cabinet_door_train.json").read_text())
        >>> sorted(info), info["cabinet-train-000"]["num_target_links"]
        (['cabinet-train-000', 'cabinet-train-001'], 2)
    """
    return write_partnet_set(
        "cabinet", split, CABINET_SETS, INFO_FILE, _VERSION, _model, n, seed, root
    )


def _model(rng: np.random.Generator, index: int, model_id: str) -> tuple[str, dict[str, Any]]:
    d = _design(rng, index)
    entry = {
        "num_target_links": len(d["doors"]),
        "partnet_mobility_id": model_id,
        "scale": 1.0,
        "density": d["density"],
        "design": d,
    }
    return _urdf(model_id, d), entry
