"""Object sets for the pick-and-place family, in ManiSkill's own YCB asset layout.

ManiSkill3's ``PickSingleYCB-v1`` reads ``<root>/info_pick_v0.json`` (per model: its
bounding box, ``scales`` and ``density``) and loads ``<root>/models/<id>/collision.ply``
(convex parts) and ``textured.obj`` (visual). :func:`generate_object_set` writes
procedurally generated objects in exactly that layout, so that ManiSkill's own loading
code serves generated and downloaded objects alike (see
:class:`torchrl_drs.envs.maniskill.tasks.pick_place.PickSingleObjectEnv`).

Two generated sets, built offline, deterministically (fixed seed) and cached:

- ``"primitives"`` (training): boxes, upright cylinders and capsules, and spheres of
  varied sizes and densities (300-1500 kg/m^3);
- ``"convex"`` (test, EGAD-like): convex hulls of 6-16 random points in a random
  ellipsoid, ``>= 200`` of them; different shapes from the training set by
  construction (no primitive is the hull of so few points). They are also smaller and
  lighter than the primitives (median height 3.5 vs 5.0 cm, mass 5 vs 43 g), a
  difference in size on top of the one in shape;
- ``"convex_sized"`` (a control for that): the same 256 shapes, each scaled so the
  set's heights follow the primitives' (rank-matched: the i-th shortest hull gets the
  primitives' height at the same quantile, less where the width limit below caps it),
  with densities that give the primitives' masses (rank-matched the same way).

Every object is graspable by the Panda with the family's action space: ``pd_ee_delta_pos``
keeps the gripper pointing down with a fixed closing direction, so an object must fit
between the fingers (0.08 m open) at any yaw. Every generated object therefore has a
horizontal circumradius <= :data:`MAX_HALF_WIDTH` (0.031 m, 9 mm of margin per side)
and a height of 0.02-0.08 m (:data:`MIN_HEIGHT`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "OBJECT_SETS",
    "MAX_HALF_WIDTH",
    "build_folder",
    "generate_object_set",
    "load_object_set",
    "object_cache_dir",
]

MAX_HALF_WIDTH = 0.031
MIN_HEIGHT = 0.02
#: set name -> (generator kind, default number of objects, seed)
OBJECT_SETS: dict[str, tuple[str, int, int]] = {
    "primitives": ("primitives", 80, 0),
    "convex": ("convex", 256, 1),
    "convex_sized": ("convex_sized", 256, 1),
}
_VERSION = 4  # bump when the generator changes: the cache key includes it
INFO_FILE = "info_pick_v0.json"


def object_cache_dir() -> Path:
    """Where generated sets are cached (``$TORCHRL_DRS_CACHE`` or ``~/.cache/torchrl_drs``).

    Examples:
        >>> from unittest import mock
        >>> with mock.patch.dict(os.environ, {"TORCHRL_DRS_CACHE": "/data/drs_cache"}):
        ...     object_cache_dir()
        PosixPath('/data/drs_cache/objects')
        >>> with mock.patch.dict(os.environ, {"TORCHRL_DRS_CACHE": ""}):
        ...     object_cache_dir() == Path.home() / ".cache" / "torchrl_drs" / "objects"
        True
    """
    root = os.environ.get("TORCHRL_DRS_CACHE") or Path.home() / ".cache" / "torchrl_drs"
    return Path(root) / "objects"


@contextlib.contextmanager
def build_folder(folder: Path) -> Iterator[Path]:
    """Yields a fresh temporary folder beside ``folder`` that becomes ``folder`` on success.

    The rename is atomic, so a reader never sees a half-written set; if another process
    finished first, its folder is kept and this one is dropped.

    Examples:
        >>> import tempfile
        >>> target = Path(tempfile.mkdtemp()) / "set"
        >>> with build_folder(target) as tmp:
        ...     _ = (tmp / "info.json").write_text("{}")
        >>> sorted(p.name for p in target.iterdir())
        ['info.json']
    """
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}-"))
    try:
        yield tmp
        tmp.rename(folder)
    except OSError:
        if not folder.is_dir():
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _primitive(rng: np.random.Generator, kind: str) -> Any:
    import trimesh

    if kind == "box":
        hx, hy = rng.uniform(0.012, 0.021, size=2)
        return trimesh.creation.box(extents=[2 * hx, 2 * hy, 2 * rng.uniform(0.012, 0.03)])
    if kind == "cylinder":
        r = rng.uniform(0.012, 0.028)
        return trimesh.creation.cylinder(
            radius=r, height=2 * rng.uniform(0.015, 0.035), sections=24
        )
    if kind == "capsule":
        r = rng.uniform(0.012, 0.025)
        return trimesh.creation.capsule(
            height=2 * rng.uniform(0.005, 0.015), radius=r, count=[16, 16]
        )
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=rng.uniform(0.015, 0.028))
    raise ValueError(kind)


def _convex(rng: np.random.Generator) -> Any:
    import trimesh

    while True:
        n = int(rng.integers(6, 17))
        axes = np.array([*rng.uniform(0.012, 0.026, size=2), rng.uniform(0.014, 0.035)])
        d = rng.normal(size=(n, 3))
        pts = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.6, 1.0, (n, 1)) * axes
        hull = trimesh.convex.convex_hull(pts)
        if hull.volume < 2e-6:  # a sliver: not a sensible object; draw again
            continue
        hull.apply_translation(-hull.bounds.mean(0))
        half_width = np.linalg.norm(hull.vertices[:, :2], axis=1).max()
        if half_width > MAX_HALF_WIDTH:
            hull.apply_scale(MAX_HALF_WIDTH / half_width)
        if hull.extents[2] < MIN_HEIGHT:  # too flat for the fingers to reach: draw again
            continue
        return hull


def _key(kind: str, n: int, seed: int) -> str:
    return hashlib.sha1(f"{kind}-{n}-{seed}-v{_VERSION}".encode()).hexdigest()[:10]


def generate_object_set(
    name: str,
    n: int | None = None,
    seed: int | None = None,
    root: str | os.PathLike | None = None,
) -> Path:
    """Writes (or finds in the cache) a generated object set; returns its folder.

    The folder holds ``info_pick_v0.json`` and ``models/<id>/{collision.ply,textured.obj}``,
    ManiSkill's YCB layout. Generation is deterministic in ``(name, n, seed)`` and takes
    about a second; a finished set is reused (the folder appears atomically).

    Args:
        name (str): ``"primitives"`` (training set), ``"convex"`` (test set) or
            ``"convex_sized"`` (the test shapes at the training set's sizes and masses).
        n (int, optional): number of objects; defaults to the set's (80 / 256).
        seed (int, optional): generator seed; defaults to the set's (0 / 1).
        root (path, optional): parent folder; defaults to :func:`object_cache_dir`.

    Examples:
        >>> import json, tempfile
        >>> folder = generate_object_set("convex", n=3, root=tempfile.mkdtemp())
        >>> info = json.loads((folder / "info_pick_v0.json").read_text())
        >>> sorted(info)
        ['convex-000', 'convex-001', 'convex-002']
        >>> (folder / "models" / "convex-000" / "collision.ply").is_file()
        True
    """
    if name not in OBJECT_SETS:
        raise ValueError(
            f"object set {name!r} is not a generated set; expected one of {sorted(OBJECT_SETS)}."
        )
    kind, default_n, default_seed = OBJECT_SETS[name]
    n = default_n if n is None else int(n)
    seed = default_seed if seed is None else int(seed)
    if n < 1:
        raise ValueError(f"object set {name!r}: n must be >= 1, got {n}.")
    parent = Path(root) if root is not None else object_cache_dir()
    folder = parent / f"{name}-n{n}-s{seed}-{_key(kind, n, seed)}"
    if (folder / INFO_FILE).is_file():
        return folder

    rng = np.random.default_rng(seed)
    with build_folder(folder) as tmp:
        _write_objects(tmp, kind, n, seed, rng)
    return folder


def _draw_objects(kind: str, n: int, rng: np.random.Generator) -> list[tuple[str, Any, float]]:
    """``(model id, mesh, density)`` of a ``"primitives"`` or ``"convex"`` set, in order."""
    out = []
    shapes = ("box", "cylinder", "capsule", "sphere")
    for i in range(n):
        if kind == "primitives":
            shape = shapes[i % len(shapes)]
            mesh, model_id = _primitive(rng, shape), f"prim-{shape}-{i:03d}"
        else:
            mesh, model_id = _convex(rng), f"convex-{i:03d}"
        out.append((model_id, mesh, float(rng.uniform(300.0, 1500.0))))
    return out


def _rank_matched(x: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """For each ``x[i]``: ``reference``'s quantile at ``x[i]``'s rank among ``x``."""
    q = (np.argsort(np.argsort(x, kind="stable"), kind="stable") + 0.5) / len(x)
    return np.quantile(reference, q)


def _sized_like_primitives(objects: list[tuple[str, Any, float]]) -> list[tuple[str, Any, float]]:
    # The convex shapes scaled to the training primitives' heights and given their
    # masses (both rank-matched), the width limit kept: what is left between the
    # sets is shape.
    _, n_ref, seed_ref = OBJECT_SETS["primitives"]
    ref = _draw_objects("primitives", n_ref, np.random.default_rng(seed_ref))
    heights = np.array([m.extents[2] for _, m, _ in objects])
    target_h = _rank_matched(heights, np.array([m.extents[2] for _, m, _ in ref]))
    target_m = _rank_matched(
        np.array([m.volume * d for _, m, d in objects]),
        np.array([m.volume * d for _, m, d in ref]),
    )
    out = []
    for (model_id, mesh, _), h, mass in zip(objects, target_h, target_m, strict=True):
        half_width = np.linalg.norm(mesh.vertices[:, :2], axis=1).max()
        scale = min(h / mesh.extents[2], MAX_HALF_WIDTH / half_width)
        mesh = mesh.copy()
        mesh.apply_scale(scale)
        out.append((model_id, mesh, float(mass / mesh.volume)))
    return out


def _write_objects(tmp: Path, kind: str, n: int, seed: int, rng: np.random.Generator) -> None:
    info: dict[str, dict[str, Any]] = {}
    if kind == "convex_sized":
        objects = _sized_like_primitives(_draw_objects("convex", n, rng))
    else:
        objects = _draw_objects(kind, n, rng)
    for model_id, mesh, density in objects:
        out = tmp / "models" / model_id
        out.mkdir(parents=True)
        # ASCII: SAPIEN's reader of trimesh's binary PLY crashed (segfault) on 2 of 256
        # convex shapes in load_multiple; the same meshes as ASCII PLY or OBJ load fine.
        mesh.export(out / "collision.ply", encoding="ascii")
        mesh.export(out / "textured.obj")
        info[model_id] = {
            "bbox": {"min": mesh.bounds[0].tolist(), "max": mesh.bounds[1].tolist()},
            "scales": [1.0],
            "density": density,
            "mass": float(mesh.volume * density),
            "generator": {"kind": kind, "seed": seed, "version": _VERSION},
        }
    (tmp / INFO_FILE).write_text(json.dumps(info, indent=1))


def load_object_set(folder: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """The model table (``info_pick_v0.json``) of an object-set folder, checked.

    Examples:
        >>> import tempfile
        >>> table = load_object_set(generate_object_set("primitives", n=4, root=tempfile.mkdtemp()))
        >>> [k.split("-")[1] for k in table]
        ['box', 'cylinder', 'capsule', 'sphere']
    """
    path = Path(folder) / INFO_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"object set folder {str(folder)!r} has no {INFO_FILE} (ManiSkill's YCB layout: "
            f"{INFO_FILE} + models/<id>/collision.ply). Fix: point to such a folder, or use "
            "objects=generated."
        )
    return json.loads(path.read_text())
