"""The open-cabinet-door family on real ManiSkill3 (CPU): generated cabinets, stages, recipes."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from torchrl_drs.envs.maniskill.assets.cabinets import generate_cabinet_set

oc = pytest.importorskip("torchrl_drs.envs.maniskill.tasks.open_cabinet_door")  # imports ManiSkill

from test_pick_place import learn_then_reuse  # noqa: E402


def _files(folder):
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def test_generated_cabinets_are_deterministic_and_disjoint(tmp_path):
    train = generate_cabinet_set("train", root=tmp_path / "a")
    assert _files(train) == _files(generate_cabinet_set("train", root=tmp_path / "b"))
    assert generate_cabinet_set("train", root=tmp_path / "a") == train  # cached
    test = generate_cabinet_set("test", root=tmp_path / "a")
    t_train = json.loads((train / "info_cabinet_door_train.json").read_text())
    t_test = json.loads((test / "info_cabinet_door_train.json").read_text())
    doors = lambda t: sum(m["num_target_links"] for m in t.values())  # noqa: E731
    assert (len(t_train), doors(t_train), len(t_test), doors(t_test)) == (2, 4, 3, 6)
    assert not set(t_train) & set(t_test)
    urdfs = lambda d: {p.read_bytes() for p in d.rglob("*.urdf")}  # noqa: E731
    assert not urdfs(train) & urdfs(test)
    designs = [m["design"] for t in (t_train, t_test) for m in t.values()]
    assert all(len(d["doors"]) >= 2 for d in designs)  # no single-door cabinets
    assert {d["layout"] for d in designs} == {"double", "stacked"}
    handles = [door["handle"] for d in designs for door in d["doors"]]
    assert {h["orientation"] for h in handles} == {"vertical", "horizontal"}
    assert {h["style"] for h in handles} == {"bar", "knob_lever"}


def _env(split: str, model_ids=None, reward_mode: str = "sparse", horizon: int = 100, **kw):
    return gym.make(
        oc.ENV_ID,
        num_envs=1,
        obs_mode="state",
        control_mode="pd_joint_vel",
        render_backend="none",
        sim_backend="physx_cpu",
        split=split,
        model_ids=model_ids,
        reward_mode=reward_mode,
        max_episode_steps=horizon,
        **kw,
    )


def _first_steps(env, policy, steps: int, seed: int | None):
    """Steps ``policy(base, phase)`` (from a reset unless ``seed`` is None).

    Returns the first step each indicator fires, the stage index and reward per step.
    """
    from torchrl_drs import stage_index

    base = env.unwrapped
    if seed is not None:
        env.reset(seed=seed, options=dict(reconfigure=True))
    first, stages, rewards, phase = {}, [], [], np.asarray(0)
    for t in range(steps):
        action, phase = policy(base, phase)
        _, reward, _, _, info = env.step(action)
        flags = [bool(info[k][0]) for k in ("handle_grasped", "open_enough", "success")]
        stages.append(int(stage_index(torch.tensor(flags))))
        rewards.append(float(reward[0]))
        for k, f in zip(("handle_grasped", "open_enough", "success"), flags, strict=True):
            if f and k not in first:
                first[k] = t
        if flags[-1]:
            break
    return first, stages, rewards


def _still(base, phase):
    return torch.zeros(1, 13), phase


def _every_door_opens_by_force(split: str) -> None:
    table, _ = oc.cabinet_set("generated", split)
    for model_id in table:
        env = _env(split, [model_id])
        seen = set()
        for seed in range(8):  # the door is drawn at each reconfiguration
            env.reset(seed=seed, options=dict(reconfigure=True))
            door = env.unwrapped.handle_link._objs[0].name
            if door in seen:
                continue
            seen.add(door)
            oc.open_by_force(env.unwrapped)
            first, stages, _ = _first_steps(env, _still, 60, seed=None)  # keeps the drive
            assert "success" in first and first["open_enough"] <= first["success"], (door, first)
            assert "handle_grasped" not in first and stages[-1] == 3, (door, first)
        env.close()
        assert len(seen) == table[model_id]["num_target_links"], (model_id, seen)


def test_every_door_opens_to_its_target_by_force():
    """All 4 training and 6 test doors; "open" without a grasp still closes to stage 3."""
    _every_door_opens_by_force("train")
    _every_door_opens_by_force("test")


def test_scripted_grasp_and_pull_fires_the_indicators_in_order():
    env = _env("test", horizon=200)
    opened = 0
    for seed in range(3):
        first, stages, _ = _first_steps(env, oc.scripted_action, 200, seed)
        assert "handle_grasped" in first, (seed, first)  # the script reaches every handle
        if "success" in first:
            opened += 1
            assert first["handle_grasped"] < first["open_enough"] <= first["success"], first
            assert stages[first["handle_grasped"]] == 1 and stages[-1] == 3
    env.close()
    assert opened >= 2, opened  # measured: 12 of 12 test episodes within 200 steps


def test_nothing_fires_when_the_robot_stands_still():
    env = _env("train")
    first, stages, _ = _first_steps(env, _still, 30, seed=0)
    env.close()
    assert first == {} and set(stages) == {0}


def test_dense_baseline_is_maniskills_cabinet_reward():
    """reward=dense: ManiSkill's own OpenCabinet reward (normalised by 5), 90% target."""
    env = _env("test", reward_mode="normalized_dense", horizon=200)
    first, _, rewards = _first_steps(env, oc.scripted_action, 200, seed=0)
    base = env.unwrapped
    assert torch.allclose(
        base.target_qpos,
        base.handle_link.joint.limits[..., 0] * 0.1 + base.handle_link.joint.limits[..., 1] * 0.9,
    )
    env.close()
    assert all(0 <= r <= 1 for r in rewards) and rewards[-1] == 1.0  # success = 5 / 5
    # reaching the handle raises the reward before the door moves
    assert rewards[first["handle_grasped"]] > rewards[0]


def test_observation_holds_the_references_extras():
    env = _env("train", ["cabinet-train-001"])
    base = env.unwrapped
    obs, _ = env.reset(seed=1)
    extra = base._get_obs_extra(base.get_info())
    keys = {
        "left_finger_pos",
        "right_finger_pos",
        "target_joint_axis",
        "target_link_pose",
        "remaining_open",
        "target_link_vel",
        "handle_vertical",
        "finger_handle_dist",
    }
    assert keys <= set(extra)
    assert torch.allclose(extra["remaining_open"], torch.ones(1, 1))  # closed at reset
    assert torch.allclose(extra["target_joint_axis"].abs(), torch.tensor([[0.0, 0.0, 1.0]]))
    fingers = torch.stack([extra["left_finger_pos"], extra["right_finger_pos"]], 1)
    handle = base.handle_link_positions()
    assert torch.allclose(
        extra["finger_handle_dist"], torch.linalg.norm(fingers - handle[:, None], dim=-1)
    )
    assert obs.shape == (1, 70) and env.action_space.shape == (13,)
    # the orientation flag follows the design, for every door of both sets
    for split in ("train", "test"):
        table, _ = oc.cabinet_set("generated", split)
        env2 = _env(split)
        for seed in range(4):
            env2.reset(seed=seed, options=dict(reconfigure=True))
            b = env2.unwrapped
            doors = table[b.model_ids_loaded[0]]["design"]["doors"]
            spec = next(d for d in doors if b.handle_link._objs[0].name.endswith(d["link"]))
            assert b.handle_vertical.item() == float(spec["handle"]["orientation"] == "vertical")
        env2.close()
    env.close()


def test_cabinet_set_errors(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="cabinets must be one of"):
        oc.cabinet_set("shapenet", "train")
    with pytest.raises(ValueError, match="split must be"):
        oc.cabinet_set("generated", "val")
    import mani_skill

    monkeypatch.setattr(mani_skill, "ASSET_DIR", tmp_path)
    with pytest.raises(FileNotFoundError, match="partnet_mobility_cabinet"):
        oc.cabinet_set("partnet", "test")
    with pytest.raises(ValueError, match="model_ids"):
        _env("train", ["not-a-cabinet"])


def _local(x: float, y: float, z: float) -> tuple[float, float, float]:
    # a cabinet-frame vector in PartNet-Mobility's link frames (root joint rpy = pi/2, 0, -pi/2:
    # link y is up, link z points out of the cabinet's front, towards -x)
    return (-y, z, -x)


def _partnet_like(root, ids=("1000", "1065")):
    """PartNet-Mobility's layout and conventions by hand: y-up link frames under a rotated
    root joint, the handle a visual named "handle" of its door link."""
    from torchrl_drs.envs.maniskill.assets._partnet_layout import box

    def cbox(size, xyz):  # a box given in the cabinet frame
        return box(tuple(abs(v) for v in _local(*size)), _local(*xyz))

    def door(k: int, y: float, axis: int) -> str:
        side = -1 if axis < 0 else 1
        panel = cbox((0.02, 0.3, 0.5), (0.01, 0.15 * side, 0.0))
        handle = cbox((0.02, 0.02, 0.12), (-0.04, 0.25 * side, 0.0))
        handle = handle.replace("<visual>", '<visual name="handle">', 1)
        origin = " ".join(f"{v:.5f}" for v in _local(-0.22, y, 0.5))
        ax = " ".join(f"{v:g}" for v in _local(0.0, 0.0, axis))
        return (
            f'<joint name="j{k}" type="revolute"><parent link="body"/><child link="door{k}"/>'
            f'<origin xyz="{origin}"/><axis xyz="{ax}"/>'
            '<limit lower="0" upper="1.5" effort="1" velocity="1"/></joint>'
            f'<link name="door{k}">{panel}{handle}</link>'
        )

    body = cbox((0.4, 0.62, 0.9), (0.0, 0.0, 0.45))
    urdf = (
        '<robot name="c"><link name="base"/><joint name="root" type="fixed"><parent link="base"/>'
        '<child link="body"/><origin rpy="1.570796 0 -1.570796"/></joint>'
        f'<link name="body">{body}</link>{door(0, 0.3, -1)}{door(1, -0.3, 1)}</robot>'
    )
    for m in ids:
        folder = root / "partnet_mobility" / "dataset" / m
        folder.mkdir(parents=True)
        (folder / "mobility_cvx.urdf").write_text(urdf)


def test_partnet_cabinets_find_handles_by_their_meshes(tmp_path, monkeypatch):
    """cabinets=partnet on files in PartNet-Mobility's layout (made here: no downloads)."""
    import mani_skill

    _partnet_like(tmp_path)
    monkeypatch.setattr(mani_skill, "ASSET_DIR", tmp_path)
    with pytest.warns(UserWarning, match="render_backend"):
        env = _env("train", horizon=200, cabinets="partnet")  # asks render_backend="none"
    base = env.unwrapped
    obs, _ = env.reset(seed=1, options=dict(reconfigure=True))
    scale = json.loads(
        (
            mani_skill.PACKAGE_ASSET_DIR / "partnet_mobility/meta/info_cabinet_door_train.json"
        ).read_text()
    )[base.model_ids_loaded[0]]["scale"]
    side = 1 if base.handle_link._objs[0].name.endswith("door1") else -1
    expected = torch.tensor([_local(-0.04, 0.25 * side, 0.0)]) * scale  # the handle's centre
    assert torch.allclose(base.handle_link_pos, expected, atol=1e-4)
    assert base.handle_vertical.item() == 1.0 and obs.shape == (1, 70)
    assert base.grasp_link._objs[0] is base.handle_link._objs[0]  # the door link itself
    # the script grasps the handle (a contact with the door link) and opens the door
    first, _, _ = _first_steps(env, oc.scripted_action, 200, seed=1)
    assert first["handle_grasped"] < first["open_enough"] <= first["success"], first
    env.close()


def test_scripted_demos_record_and_convert(tmp_path):
    from torchrl_drs.demos import load_maniskill_demos

    path = tmp_path / "open_cabinet_door_train.h5"
    stats = oc.FAMILY.make_demos(1, path, split="test", verbose=False)
    assert stats["demos"] == 1 and 0 < stats["success_rate"] <= 1
    td = load_maniskill_demos(path, oc.FAMILY.indicators)
    assert td["next", "stage"][-1].item() == 3 and td["next", "success"][-1].item()
    # the two indicator columns are the monotone closure of the stages
    stage = td["next", "stage"].squeeze(-1)
    closure = torch.stack([stage >= 1, stage >= 2], -1).float()
    assert torch.equal(td["next", "observation"][:, -2:], closure)
    assert td["action"].shape[-1] == 13


def test_learn_then_reuse_on_test_doors(tmp_path):
    _, rows, meta, sampled = learn_then_reuse(tmp_path, "open_cabinet_door")
    assert {"train/reach_grasped", "train/reach_open", "eval/success_rate"} <= set(rows[0])
    assert meta["n_stages"] == 3 and meta["indicator_names"] == ["grasped", "open"]
    assert sampled and all(-2 - 1 / 9 - 1e-6 <= x <= -1 for x in sampled)  # K=3 band
