"""The pick_cube family's scripted demonstrator on real ManiSkill3 PickCube-v1 (CPU)."""

from __future__ import annotations

import json

from torchrl_drs.cli import demos
from torchrl_drs.demos import load_maniskill_demos
from torchrl_drs.envs import get_family


def test_drs_demos_pick_cube_writes_success_demos(tmp_path):
    # the command the GPU check runs (scripts/gpu_check.sh: --num 20), with fewer demos
    out = tmp_path / "demos" / "pick_cube.h5"
    demos(["pick_cube", "--num", "3", "--out", str(out)])
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["env_info"]["env_id"] == "PickCube-v1"
    assert "split" not in meta["env_info"]["env_kwargs"]  # PickCube-v1 takes no split keyword
    assert len(meta["episodes"]) == 3 and all(ep["success"] for ep in meta["episodes"])
    fam = get_family("pick_cube")
    td = load_maniskill_demos(out, dict(fam.indicators), success_key=fam.success_key)
    assert td["next", "observation"].shape[-1] == 44  # 42 state features + 2 indicators
    for ep in range(3):  # every demo goes through the stages in order and ends in success
        stage = td["next", "stage"][td["episode"] == ep].reshape(-1)
        assert bool((stage[1:] >= stage[:-1]).all()) and int(stage[-1]) == fam.n_stages
        assert bool(td["next", "success"][td["episode"] == ep][-1])
