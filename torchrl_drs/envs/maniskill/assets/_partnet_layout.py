"""What the generated articulation sets (faucets, cabinets) share: PartNet-Mobility's layout.

A set is a folder with a model table (``<info_file>``: model id -> entry) and
``dataset/<id>/mobility_cvx.urdf``, as ManiSkill's PartNet-Mobility tasks read them;
the URDFs are built from primitives (:func:`box`, :func:`cylinder`).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from torchrl_drs.envs.maniskill.assets.objects import build_folder, object_cache_dir

Vec3 = tuple[float, float, float]
URDF_NAME = "mobility_cvx.urdf"


def _element(geometry: str, xyz: Vec3, rpy: Vec3) -> str:
    origin = (
        f'<origin xyz="{xyz[0]:.5f} {xyz[1]:.5f} {xyz[2]:.5f}" '
        f'rpy="{rpy[0]:.5f} {rpy[1]:.5f} {rpy[2]:.5f}"/>'
    )
    geom = f"<geometry>{geometry}</geometry>"
    return f"<visual>{origin}{geom}</visual><collision>{origin}{geom}</collision>"


def box(size: Vec3, xyz: Vec3, rpy: Vec3 = (0.0, 0.0, 0.0)) -> str:
    """A box of full extents ``size`` at ``xyz`` / ``rpy`` in its link's frame.

    Examples:
        >>> box((0.1, 0.2, 0.3), (0.0, 0.0, 0.15)).count("<box")
        2
    """
    return _element(f'<box size="{size[0]:.5f} {size[1]:.5f} {size[2]:.5f}"/>', xyz, rpy)


def cylinder(radius: float, length: float, xyz: Vec3, rpy: Vec3 = (0.0, 0.0, 0.0)) -> str:
    """A cylinder along its local z at ``xyz`` / ``rpy`` in its link's frame.

    Examples:
        >>> 'radius="0.01000"' in cylinder(0.01, 0.1, (0.0, 0.0, 0.0))
        True
    """
    return _element(f'<cylinder radius="{radius:.5f}" length="{length:.5f}"/>', xyz, rpy)


def write_partnet_set(
    kind: str,
    split: str,
    sets: dict[str, tuple[int, int]],
    info_file: str,
    version: int,
    make_model: Callable[[np.random.Generator, int, str], tuple[str, dict[str, Any]]],
    n: int | None = None,
    seed: int | None = None,
    root: str | os.PathLike | None = None,
) -> Path:
    """Writes (or finds in the cache) a generated set in PartNet-Mobility's layout.

    ``make_model(rng, index, model_id) -> (urdf text, table entry)`` makes model
    ``<kind>-<split>-<index>`` from one generator seeded with the split's seed, so a set
    is byte-identical wherever it is rebuilt; the cache key holds kind, split, size,
    seed and ``version`` (bump it when a generator changes).

    Args:
        kind (str): ``"faucet"`` or ``"cabinet"``: names the folder and the models.
        split (str): a key of ``sets``.
        sets (dict): split name -> (default size, seed).
        info_file (str): the table's file name (the one ManiSkill's task reads).
        version (int): the generator's version.
        make_model: see above.
        n (int, optional): the set's size (default: the split's).
        seed (int, optional): the generator's seed (default: the split's).
        root (path, optional): parent folder (default: ``~/.cache/torchrl_drs/objects``).

    Examples:
        >>> import tempfile
        >>> make = lambda rng, i, name: (f'<robot name="{name}"/>', {"scale": 1.0})
        >>> folder = write_partnet_set("toy", "train", {"train": (2, 0)}, "info.json", 1, make,
        ...                            root=tempfile.mkdtemp())
        >>> sorted(p.name for p in (folder / "dataset").iterdir())
        ['toy-train-000', 'toy-train-001']
    """
    if split not in sets:
        raise ValueError(f"{kind} split must be one of {sorted(sets)}, got {split!r}.")
    default_n, default_seed = sets[split]
    n = default_n if n is None else int(n)
    seed = default_seed if seed is None else int(seed)
    parent = Path(root) if root is not None else object_cache_dir()
    key = hashlib.sha1(f"{kind}-{split}-{n}-{seed}-v{version}".encode()).hexdigest()[:10]
    folder = parent / f"{kind}s-{split}-n{n}-s{seed}-{key}"
    if (folder / info_file).is_file():
        return folder
    rng = np.random.default_rng(seed)
    with build_folder(folder) as tmp:
        info: dict[str, Any] = {}
        for i in range(n):
            model_id = f"{kind}-{split}-{i:03d}"
            urdf, info[model_id] = make_model(rng, i, model_id)
            out = tmp / "dataset" / model_id
            out.mkdir(parents=True)
            (out / URDF_NAME).write_text(urdf)
        (tmp / info_file).write_text(json.dumps(info, indent=1))
    return folder


def load_partnet_set(folder: Path, info_file: str) -> tuple[dict[str, Any], dict[str, Path]]:
    """The model table of a set and each model's URDF path.

    Examples:
        >>> import tempfile
        >>> make = lambda rng, i, name: (f'<robot name="{name}"/>', {"scale": 1.0})
        >>> folder = write_partnet_set("toy", "train", {"train": (1, 0)}, "info.json", 1, make,
        ...                            root=tempfile.mkdtemp())
        >>> table, urdfs = load_partnet_set(folder, "info.json")
        >>> table, urdfs["toy-train-000"].name
        ({'toy-train-000': {'scale': 1.0}}, 'mobility_cvx.urdf')
    """
    table = json.loads((folder / info_file).read_text())
    return table, {m: folder / "dataset" / m / URDF_NAME for m in table}


def maniskill_partnet_table(info_file: str) -> dict[str, Any]:
    """ManiSkill's own PartNet-Mobility model table (``<package assets>/partnet_mobility/meta``).

    Examples:
        >>> len(maniskill_partnet_table("info_cabinet_door_train.json"))
        42
    """
    from mani_skill import PACKAGE_ASSET_DIR

    return json.loads((PACKAGE_ASSET_DIR / "partnet_mobility/meta" / info_file).read_text())


def downloaded_urdfs(ids: list[str], option: str, split: str, download_id: str) -> dict[str, Path]:
    """The URDFs of downloaded PartNet-Mobility models, or an error naming the download.

    As ManiSkill's loader, ``mobility_cvx.urdf`` first, else ``mobility_fixed.urdf``.
    ``option`` and ``download_id`` name the config choice (e.g. ``faucets='partnet'``)
    and ManiSkill's asset id in the error.

    Examples:
        >>> try:
        ...     downloaded_urdfs(["no-such-id"], "cabinets", "train", "partnet_mobility_cabinet")
        ... except FileNotFoundError as e:
        ...     print(str(e).split(";")[0])
        cabinets='partnet' needs the downloaded PartNet-Mobility models
    """
    from mani_skill import ASSET_DIR

    dataset = Path(ASSET_DIR) / "partnet_mobility/dataset"
    urdfs = {}
    for m in ids:
        path = dataset / m / URDF_NAME
        fixed = path.parent / "mobility_fixed.urdf"
        urdfs[m] = fixed if not path.is_file() and fixed.is_file() else path
    missing = [m for m, p in urdfs.items() if not p.is_file()]
    if missing:
        raise FileNotFoundError(
            f"{option}='partnet' needs the downloaded PartNet-Mobility models; {len(missing)} "
            f"of {len(ids)} {split} models are missing under {dataset} (e.g. {missing[0]}). "
            f"Fix: `python -m mani_skill.utils.download_asset {download_id}` (needs network), "
            f"or {option}=generated to work offline."
        )
    return urdfs
