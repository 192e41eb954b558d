"""The pick-and-place family on real ManiSkill3 (CPU): object sets, stages, demos, recipes."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module

from torchrl_drs.envs.maniskill.assets.objects import (
    MAX_HALF_WIDTH,
    generate_object_set,
    load_object_set,
)
from torchrl_drs.trainer import ConfigError, validate_config

pp = pytest.importorskip(
    "torchrl_drs.envs.maniskill.tasks.pick_place"
)  # imports ManiSkill (Vulkan set up)

from test_recipes import read_metrics, run  # noqa: E402

OBJECT_NAMES = ("primitives", "convex", "convex_sized")


def _files(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


@pytest.mark.parametrize("name", ["primitives", "convex", "convex_sized"])
def test_generated_sets_are_deterministic_and_graspable(tmp_path, name):
    a = generate_object_set(name, root=tmp_path / "a")
    b = generate_object_set(name, root=tmp_path / "b")
    assert _files(a) == _files(b)  # byte-identical from the same seed
    assert generate_object_set(name, root=tmp_path / "a") == a  # cached: found again
    table = load_object_set(a)
    assert len(table) == (80 if name == "primitives" else 256)
    import trimesh

    for model_id, meta in table.items():
        mesh = trimesh.load(a / "models" / model_id / "collision.ply")
        assert mesh.is_watertight and mesh.volume > 0
        assert np.linalg.norm(mesh.vertices[:, :2], axis=1).max() <= MAX_HALF_WIDTH + 1e-6
        height = mesh.bounds[1, 2] - mesh.bounds[0, 2]
        assert 0.02 <= height <= 0.08, (model_id, height)
        assert np.allclose(meta["bbox"]["min"], mesh.bounds[0], atol=1e-6)
        if name != "convex_sized":  # its densities are chosen to match masses
            assert 300 <= meta["density"] <= 1500
    # every collision file loads through the loader ManiSkill's YCB builder uses
    import sapien

    material = sapien.physx.get_default_material()
    for model_id in table:
        file = str(a / "models" / model_id / "collision.ply")
        shapes = sapien.physx.PhysxCollisionShapeConvexMesh.load_multiple(
            filename=file, scale=[1, 1, 1], material=material
        )
        assert len(shapes) == 1
    if name == "primitives":
        kinds = {k.split("-")[1] for k in table}
        assert kinds == {"box", "cylinder", "capsule", "sphere"}


def test_the_sized_test_set_is_the_test_shapes_at_the_training_sizes(tmp_path):
    """``convex_sized``: each convex shape scaled (same vertices up to one factor); heights
    and masses distributed as the primitives' (rank-matched), the width limit kept."""
    import trimesh

    folder = {n: generate_object_set(n, root=tmp_path) for n in OBJECT_NAMES}
    tables = {n: load_object_set(f) for n, f in folder.items()}
    assert list(tables["convex_sized"]) == list(tables["convex"])
    factors = []
    for model_id in tables["convex"]:
        a, b = (
            trimesh.load(folder[n] / "models" / model_id / "collision.ply")
            for n in ("convex", "convex_sized")
        )
        factor = b.extents[2] / a.extents[2]
        assert np.allclose(b.vertices, a.vertices * factor, atol=1e-6)
        factors.append(factor)
    assert np.median(factors) > 1.2  # the test shapes are smaller: scaled up

    def quartiles(name, key):
        if key == "height":
            x = [m["bbox"]["max"][2] - m["bbox"]["min"][2] for m in tables[name].values()]
        else:
            x = [m["mass"] for m in tables[name].values()]
        return np.quantile(x, [0.25, 0.5, 0.75])

    for key in ("height", "mass"):
        ref, sized, plain = (quartiles(n, key) for n in ("primitives", "convex_sized", "convex"))
        assert np.allclose(sized, ref, rtol=0.05), (key, sized, ref)
        assert not np.allclose(plain, ref, rtol=0.2), (key, plain, ref)
    assert pp.object_set("generated_sized", "train", cache=str(tmp_path)).model_ids == list(
        tables["primitives"]
    )
    assert pp.object_set("generated_sized", "test", cache=str(tmp_path)).model_ids == list(
        tables["convex"]
    )


def test_train_and_test_sets_are_disjoint(tmp_path):
    train = generate_object_set("primitives", root=tmp_path)
    test = generate_object_set("convex", root=tmp_path)
    assert not set(load_object_set(train)) & set(load_object_set(test))
    meshes = lambda d: {p.read_bytes() for p in d.rglob("collision.ply")}  # noqa: E731
    assert not meshes(train) & meshes(test)


def test_object_set_errors(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="objects must be one of"):
        pp.object_set("shapenet", "train")
    with pytest.raises(ValueError, match="no held-out test objects"):
        pp.object_set("ycb", "test")
    import mani_skill

    monkeypatch.setattr(mani_skill, "ASSET_DIR", tmp_path)  # an empty asset folder
    with pytest.raises(FileNotFoundError, match="download_asset ycb"):
        pp.object_set("ycb", "train")
    with pytest.raises(FileNotFoundError, match="mani_skill2_egad"):
        pp.object_set("egad", "test")
    objs = pp.object_set("generated", "train", cache=str(tmp_path), n=4)
    with pytest.raises(ValueError, match="model_ids"):
        objs.select(["prim-box-000", "not-a-model"])


def _rollout(split: str, seed: int) -> tuple[dict[str, int], list[int]]:
    import gymnasium as gym

    env = gym.make(
        pp.ENV_ID,
        num_envs=1,
        obs_mode="state",
        control_mode="pd_ee_delta_pos",
        render_backend="none",
        sim_backend="physx_cpu",
        split=split,
    )
    base = env.unwrapped
    _, info = env.reset(seed=seed)
    phase, first, stages = np.asarray(0), {}, []
    keys = ["is_grasped", "is_obj_placed", "success"]
    from torchrl_drs import stage_index

    for t in range(100):
        action, phase = pp.scripted_action(base, phase)
        _, _, terminated, _, info = env.step(action)
        ind = torch.tensor([bool(info[k][0]) for k in keys])
        stages.append(int(stage_index(ind)))
        for k in keys:
            if ind[keys.index(k)] and k not in first:
                first[k] = t
        if terminated[0]:
            break
    env.close()
    return first, stages


@pytest.mark.parametrize("split,seed", [("train", 0), ("train", 1), ("test", 1), ("test", 2)])
def test_scripted_rollout_fires_stages_in_order(split, seed):
    first, stages = _rollout(split, seed)
    assert set(first) == {"is_grasped", "is_obj_placed", "success"}, first
    assert first["is_grasped"] < first["is_obj_placed"] <= first["success"], first
    assert stages[first["is_grasped"]] >= 1 and stages[first["is_obj_placed"]] >= 2
    assert stages[-1] == 3 and max(stages[: first["is_grasped"]], default=0) == 0


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> tuple[Path, dict[str, float]]:
    out = tmp_path_factory.mktemp("demos") / "pick_place_train.h5"
    stats = pp.FAMILY.make_demos(3, out, verbose=False)
    return out, stats


def test_demos_generate_in_maniskill_format_and_convert(demos):
    from torchrl_drs.demos import load_maniskill_demos

    path, stats = demos
    assert stats["demos"] == 3 and stats["success_rate"] > 0
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["env_info"]["env_id"] == pp.ENV_ID and len(meta["episodes"]) == 3
    assert all(ep["success"] for ep in meta["episodes"])
    td = load_maniskill_demos(path, pp.FAMILY.indicators)
    assert td["episode"].unique().tolist() == [0, 1, 2]
    with h5py.File(path) as f:
        recorded = torch.as_tensor(np.asarray(f["traj_0"]["obs"]), dtype=torch.float32)
    ep0 = td[td["episode"] == 0]
    assert ep0["next", "observation"].shape[-1] == recorded.shape[-1] + 2  # + grasped, placed
    assert torch.equal(ep0["next", "observation"][:, :-2], recorded[1:])
    assert ep0["next", "stage"][-1].item() == 3 and ep0["next", "success"][-1].item()
    assert ep0["stage"][0].item() in (0, 2)  # a start can already be "placed" (goal at the object)
    # the appended indicator columns are the monotone closure of the stage
    stage = td["next", "stage"].squeeze(-1)
    assert torch.equal(td["next", "observation"][:, -2], (stage >= 1).float())
    assert torch.equal(td["next", "observation"][:, -1], (stage >= 2).float())


def _without_info(path: Path, folder: Path) -> Path:
    """A copy of ``path``'s first episode without the info entries (as ManiSkill's own files are)."""
    copy = folder / "plain.h5"
    shutil.copy(path, copy)
    meta = json.loads(path.with_suffix(".json").read_text())
    meta["episodes"] = meta["episodes"][:1]
    copy.with_suffix(".json").write_text(json.dumps(meta))
    with h5py.File(copy, "a") as f:
        del f["traj_0"]["info"]
    return copy


def test_demos_without_indicators_are_replayed(demos, tmp_path):
    """ManiSkill's own files have no info entries: the loader replays them on the simulator."""
    from torchrl_drs.demos import load_maniskill_demos

    path, _ = demos
    replayed = load_maniskill_demos(_without_info(path, tmp_path), pp.FAMILY.indicators)
    stored = load_maniskill_demos(path, pp.FAMILY.indicators)
    ep0 = stored[stored["episode"] == 0]
    assert torch.allclose(replayed["next", "observation"], ep0["next", "observation"], atol=1e-3)
    assert torch.equal(replayed["next", "stage"], ep0["next", "stage"])


@pytest.fixture(scope="module")
def dense_demos(tmp_path_factory) -> Path:
    """The ``demos`` fixture's episodes, recorded in the dense reward's mode."""
    out = tmp_path_factory.mktemp("dense_demos") / "pick_place_train.h5"
    pp.FAMILY.make_demos(3, out, verbose=False, reward_mode="normalized_dense")
    return out


def test_demos_recorded_in_a_reward_mode_carry_its_rewards(demos, dense_demos, tmp_path):
    """drs-demos --reward-mode: same seed, same episodes; the loader returns that mode's rewards."""
    from torchrl_drs.demos import load_maniskill_demos

    sparse_path, _ = demos
    meta = json.loads(dense_demos.with_suffix(".json").read_text())
    assert meta["env_info"]["env_kwargs"]["reward_mode"] == "normalized_dense"
    with h5py.File(sparse_path) as f, h5py.File(dense_demos) as g:
        assert sorted(f) == sorted(g)
        for name in f:  # the reward mode changes nothing but the rewards
            assert np.array_equal(f[name]["actions"], g[name]["actions"])
            assert np.array_equal(f[name]["obs"], g[name]["obs"])
        recorded = torch.as_tensor(np.asarray(g["traj_0"]["rewards"]), dtype=torch.float32)
        sparse = torch.as_tensor(np.asarray(f["traj_0"]["rewards"]), dtype=torch.float32)
    td = load_maniskill_demos(dense_demos, pp.FAMILY.indicators, reward_mode="normalized_dense")
    ep0 = td[td["episode"] == 0]
    assert torch.equal(ep0["next", "reward"].squeeze(-1), recorded)
    # ManiSkill's normalised dense reward: in (0, 1], 1 at success, above the reach-only
    # term (<= 1/6) once grasped
    reward, stage = td["next", "reward"].squeeze(-1), td["next", "stage"].squeeze(-1)
    assert ((reward > 0) & (reward <= 1)).all()
    assert torch.equal(reward[stage == 3], torch.ones(int((stage == 3).sum())))
    assert (reward[stage == 1] > 1 / 6).all()
    assert "reward" not in load_maniskill_demos(dense_demos, pp.FAMILY.indicators)["next"].keys()
    sparse_td = load_maniskill_demos(sparse_path, pp.FAMILY.indicators, reward_mode="sparse")
    assert torch.equal(sparse_td[sparse_td["episode"] == 0]["next", "reward"].squeeze(-1), sparse)
    with pytest.raises(ValueError, match=r"reward_mode='sparse'; .*--reward-mode normalized_dense"):
        load_maniskill_demos(sparse_path, pp.FAMILY.indicators, reward_mode="normalized_dense")
    # a file without the info entries is replayed: in the asked mode, whatever it recorded
    copy = _without_info(sparse_path, tmp_path)
    replayed = load_maniskill_demos(copy, pp.FAMILY.indicators, reward_mode="normalized_dense")
    assert torch.allclose(replayed["next", "reward"].squeeze(-1), recorded, atol=1e-3)


def test_dense_reward_reuse_run_trains_on_demo_rows_with_their_recorded_reward(
    demos, dense_demos, tmp_path
):
    run_dir = tmp_path / "reuse"
    small = [a for a in SMALL if not a.startswith("reward.")]  # no discriminator here
    proc = run(
        "drs-reuse",
        "task=pick_place_test",
        *small,
        "reward=dense",
        f"demos={dense_demos}",
        "algo.demo_ratio=0.5",
        "total_steps=400",
        f"hydra.run.dir={run_dir}",
        timeout=600,
    )
    assert "demo transitions -> the agent's replay (32 of 64 rows per update" in proc.stdout
    rows = [r for r in read_metrics(run_dir) if r.get("train/sampled_reward_demo")]
    demo = [float(r["train/sampled_reward_demo"]) for r in rows]
    agent = [float(r["train/sampled_reward"]) for r in rows]
    # demo rows grasp and place (reward > 1/6 there); a fresh agent's rows mostly reach
    assert rows and all(0 < d <= 1 for d in demo) and all(0 < a <= 1 for a in agent)
    assert sum(demo) / len(demo) > sum(agent) / len(agent)
    wrong = run(  # the sparse-recorded demos: refused, not trained on with their 0/1 rewards
        "drs-reuse",
        "task=pick_place_test",
        *small,
        "reward=dense",
        f"demos={demos[0]}",
        "algo.demo_ratio=0.5",
        f"hydra.run.dir={tmp_path / 'wrong'}",
        check=False,
    )
    assert wrong.returncode != 0, wrong.stdout[-2000:]
    assert (
        "reward_mode='sparse'" in wrong.stderr and "--reward-mode normalized_dense" in wrong.stderr
    )
    assert not (tmp_path / "wrong" / "metrics.csv").exists()


def _cfg(phase: str, *overrides: str):
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return compose(phase, overrides=list(overrides))


def test_objects_group_selects_the_set():
    assert _cfg("learn", "task=pick_place_train").task.env.objects == "generated"
    ycb = _cfg("learn", "task=pick_place_train", "objects=ycb").task.env
    assert ycb.objects == "ycb" and list(ycb.model_ids) == list(pp.YCB_TRAIN_IDS)
    assert _cfg("reuse", "task=pick_place_test", "objects=egad").task.env.split == "test"
    sized = _cfg("reuse", "task=pick_place_test", "objects=generated_sized", "reward=dense")
    validate_config(sized)
    assert sized.task.env.objects == "generated_sized"
    with pytest.raises(ConfigError, match="objects"):
        validate_config(_cfg("learn", "task=navigation_train", "objects=generated"))


SMALL = [
    "algo.collector.num_envs=4",
    "algo.collector.train_every=32",
    "algo.utd=0.125",
    "algo.replay.batch_size=64",
    "algo.agent.hidden=32",
    "algo.agent.depth=2",
    "algo.collector.learning_starts=300",
    "reward.disc.batch_size=64",
    "log_every=400",
    "eval.every=800",
    "eval.episodes=2",
    "eval.num_envs=2",
    "task.env.max_episode_steps=50",
    "progress=false",
]


def learn_then_reuse(tmp_path, family: str, *learn_extra: str):
    """``drs-learn task=<family>_train`` then ``drs-reuse task=<family>_test`` (tiny budgets).

    Returns the learning run's stdout and metrics rows, its reward metadata, and the
    reuse run's sampled (learned) rewards.
    """
    from torchrl_drs import load_reward

    learn_dir, reuse_dir = tmp_path / "learn", tmp_path / "reuse"
    proc = run(
        "drs-learn",
        f"task={family}_train",
        *SMALL,
        *learn_extra,
        "total_steps=1200",
        f"hydra.run.dir={learn_dir}",
        timeout=600,
    )
    _, meta = load_reward(learn_dir / "reward.pt")
    run(
        "drs-reuse",
        f"task={family}_test",
        *SMALL,
        f"reward.checkpoint={learn_dir / 'reward.pt'}",
        "total_steps=400",
        f"hydra.run.dir={reuse_dir}",
        timeout=600,
    )
    sampled = [
        float(r["train/sampled_reward"])
        for r in read_metrics(reuse_dir)
        if r.get("train/sampled_reward")
    ]
    return proc.stdout, read_metrics(learn_dir), meta, sampled


@pytest.fixture(scope="module")
def learned(demos, tmp_path_factory):
    """A tiny learn -> reuse pair on the pick-and-place family: (its folder, its results)."""
    folder = tmp_path_factory.mktemp("learned")
    return folder, learn_then_reuse(folder, "pick_place", f"demos={demos[0]}")


def test_learn_then_reuse_on_test_objects(learned):
    _, (stdout, rows, meta, sampled) = learned
    assert "demo states -> stage buffer B_3" in stdout
    assert {"train/reach_grasped", "train/reach_placed", "eval/success_rate"} <= set(rows[0])
    rates = [
        float(r["time/window_env_steps_per_s"])
        for r in rows
        if r.get("time/window_env_steps_per_s")
    ]
    assert rates and all(x > 0 for x in rates)  # per-window rate beside the cumulative one
    trained = [r for r in rows if r.get("disc/accuracy_head2")]
    assert trained and int(trained[-1]["disc/buffer3"]) > 0
    assert meta["n_stages"] == 3 and meta["indicator_names"] == ["grasped", "placed"]
    assert sampled and all(-2 - 1 / 9 - 1e-6 <= x <= -1 for x in sampled)  # K=3: [-2-1/9, -1]


def test_dense_baseline_is_maniskills_own_reward():
    """reward=dense reads ManiSkill's normalised dense reward of the same env."""
    from torchrl_drs.envs import ManiSkillEnv

    env = ManiSkillEnv(
        pp.ENV_ID, 2, control_mode="pd_ee_delta_pos", reward_mode="normalized_dense", seed=0
    )
    td = env.rollout(5)
    reward = td["next", "reward"]
    # reaching term 1 - tanh(5 d) alone: in (0, 1/6] before any grasp, never exactly 0
    assert reward.shape == (2, 5, 1) and (reward > 0).all() and (reward <= 1).all()
    base = env._subs[0].base
    d = (base.obj.pose.p - base.agent.tcp.pose.p).norm(dim=-1)
    expected = (1 - torch.tanh(5 * d)) / 6  # ManiSkill's formula, not grasped
    assert torch.allclose(reward[0, -1], expected.float(), atol=1e-5)
    env.close()


def test_demo_noise_is_executed_and_recorded_and_models_are_counted(tmp_path):
    import h5py

    ids = pp.object_set("generated", "train").model_ids[:2]
    plain = pp.FAMILY.make_demos(2, tmp_path / "plain.h5", verbose=False, model_ids=ids)
    noisy = pp.FAMILY.make_demos(
        4,
        tmp_path / "noisy.h5",
        verbose=False,
        model_ids=ids,
        action_noise=0.2,
        stratify=True,
        max_attempts=60,
    )
    with h5py.File(tmp_path / "plain.h5") as f:
        grip_plain = torch.cat([torch.as_tensor(f[k]["actions"][:, -1]) for k in f])
    with h5py.File(tmp_path / "noisy.h5") as f:
        grip_noisy = torch.cat([torch.as_tensor(f[k]["actions"][:, -1]) for k in f])
    assert set(grip_plain.abs().unique().tolist()) == {1.0}  # the script's own: open / closed
    assert (grip_noisy.abs() < 0.999).float().mean() > 0.3  # what was executed, recorded
    assert sum(plain["per_model"].values()) == 2 and set(noisy["per_model"]) == set(ids)
    assert noisy["per_model"] == {ids[0]: 2, ids[1]: 2}  # stratified: ceil(4 / 2) each
    # the counts are in the file too: each episode's model, and the set's per-model counts
    meta = json.loads((tmp_path / "noisy.json").read_text())
    assert meta["per_model"] == noisy["per_model"]
    assert sorted(e["model_id"] for e in meta["episodes"]) == sorted([ids[0]] * 2 + [ids[1]] * 2)
    with h5py.File(tmp_path / "noisy.h5") as f:  # and the episodes are still the file's
        assert sorted(f) == sorted(f"traj_{e['episode_id']}" for e in meta["episodes"])
    from torchrl_drs.demos import load_maniskill_demos

    loaded = load_maniskill_demos(tmp_path / "noisy.h5", pp.FAMILY.indicators)  # still readable
    assert loaded["episode"].unique().numel() == 4
    before = (tmp_path / "plain.h5").read_bytes()
    with pytest.raises(ValueError, match="cannot cover the 2 models"):
        pp.FAMILY.make_demos(1, tmp_path / "plain.h5", model_ids=ids, allow_missing_models=False)
    assert (tmp_path / "plain.h5").read_bytes() == before  # a refusal leaves the file alone
    assert not list(tmp_path.glob(".*partial*"))


def test_evaluation_says_how_many_models_it_covered():
    from torchrl_drs.builders import make_env
    from torchrl_drs.metrics import evaluate

    cfg = _cfg("learn", "task=pick_place_test", "task.env.reconfiguration_freq=1")
    env = make_env(cfg, 2, seed=0)
    ids = env.base_env.model_ids
    assert len(ids) == 2 and all(isinstance(m, str) for m in ids)
    out = evaluate(env, None, 6, 5, ["grasped", "placed", "success"])  # random actions
    assert out["eval/episodes"] == 6 and 2 <= out["eval/models"] <= 6
    env.close()
    # the CPU configs' new model every 4 episodes per env: evaluation still gets new ones
    # every round (it covered 2 models in 3 rounds of 2 before)
    cfg = _cfg("learn", "task=pick_place_test")
    assert cfg.task.env.reconfiguration_freq == 4
    env = make_env(cfg, 2, seed=0)
    out = evaluate(env, None, 6, 3, ["grasped", "placed", "success"])
    assert out["eval/models"] >= 4
    env.close()


def test_an_env_that_keeps_its_models_gets_new_ones_by_truncation_and_in_evaluation():
    """The GPU path for model variety (reconfiguration_freq=0), on CPU envs that behave alike."""
    from torchrl_drs.builders import make_env
    from torchrl_drs.metrics import evaluate

    keep = ["task.env.reconfiguration_freq=0", "task.env.max_episode_steps=50"]
    cfg = _cfg("learn", "task=pick_place_test", *keep, "task.env.reconfigure_every=3")
    env = make_env(cfg, 2, seed=0)
    base = env.base_env
    assert base.reconfigures_itself and base.reconfigure_every == 3
    env.reset()
    first = base.model_ids
    roll = env.rollout(7, break_when_any_done=False)  # torchrl resets the done envs itself
    truncated = roll["next", "truncated"][..., 0]
    assert truncated[:, 2].all() and truncated[:, 5].all()  # every episode, every 3 steps
    assert not truncated[:, [0, 1, 3, 4, 6]].any() and not roll["next", "terminated"].any()
    assert base.model_ids != first  # the full reset after the truncation drew new models
    env.close()

    # without reconfigure_every the scenes keep their models, also across full resets...
    env = make_env(_cfg("learn", "task=pick_place_test", *keep), 2, seed=0)
    base = env.base_env
    assert not base.reconfigures_itself
    env.reset()  # the first reset after seeding loads the seeds' models
    first = base.model_ids
    env.reset()
    assert base.model_ids == first
    # ...but evaluation asks for new ones every round, and says how many it covered
    out = evaluate(env, None, 6, 3, ["grasped", "placed", "success"])  # random actions
    assert out["eval/models"] >= 4  # 3 rounds x 2 scenes (of 256 test shapes), not 2
    env.close()


def test_first_episodes_record_each_episodes_model():
    """The rollout behind evaluation and the per-object recipes: one model per episode, in order."""
    from torchrl_drs.builders import make_env
    from torchrl_drs.envs.toy.point_pick_place import PointPickPlaceEnv
    from torchrl_drs.rollouts import rollout_first_episodes

    keep = ["task.env.reconfiguration_freq=0", "task.env.max_episode_steps=50"]
    env = make_env(_cfg("learn", "task=pick_place_test", *keep), 2, seed=0)
    base = env.base_env
    env.reset()
    held = base.model_ids
    eps = rollout_first_episodes(env, None, 5, 3, keys=[("next", "stage")], new_models=False)
    # 3 rounds of 2 envs, cut to 5; the env kept its models: the same pair every round
    assert eps.model_ids == (held * 3)[:5] and eps.rollout.batch_size == (5, 3)
    assert list(eps.rollout.keys(True, True)) == [("next", "stage")]
    eps = rollout_first_episodes(env, None, 6, 3)  # default: new models (a model set)
    assert eps.model_ids[-2:] == base.model_ids  # the last round's, as the env reports them
    assert len(set(eps.model_ids)) >= 4 and eps.valid.all()  # 3 steps < 50: no episode ends
    env.close()
    point = PointPickPlaceEnv(num_envs=2, seed=0, max_steps=5)
    with pytest.raises(ValueError, match="cannot load new models"):
        rollout_first_episodes(point, None, 2, 5, new_models=True)


def test_reconfigure_every_is_checked():
    from torchrl_drs.envs import ManiSkillEnv

    with pytest.raises(ValueError, match="reconfigure_every must be an int >= 0"):
        ManiSkillEnv(pp.ENV_ID, 1, reconfigure_every=-1)


def test_seeded_envs_start_on_their_own_models():
    """Env i's first episode after seeding is gym.make(...).reset(seed=seed + i)'s, model included."""
    import gymnasium as gym

    from torchrl_drs.envs import ManiSkillEnv

    kw = dict(control_mode="pd_ee_delta_pos", objects="generated", split="test")
    env = ManiSkillEnv(pp.ENV_ID, 3, seed=5, reconfiguration_freq=4, **kw)
    env.reset()
    ids = env.model_ids
    assert len(set(ids)) > 1  # not one model for all (ManiSkill's construction seeds)
    for i in range(3):
        raw = gym.make(pp.ENV_ID, num_envs=1, obs_mode="state", **kw)
        raw.reset(seed=5 + i)
        assert ids[i] == raw.unwrapped.model_ids_loaded[0]
        raw.close()
    env.close()


def test_object_breakdown_recipe(learned, tmp_path, capsys):
    """``recipes/object_breakdown.py``: one row per episode, on each set's own objects."""
    from test_inspect import _recipe

    module = _recipe("object_breakdown")
    folder, _ = learned
    out = tmp_path / "objects.csv"
    sized = "pick_place_test objects=generated_sized"
    module.main(
        [str(folder / "learn" / "reward.pt"), "--agent", str(folder / "learn"),
         "--episodes", "3", "--num-envs", "3", "--csv", str(out),
         "--task", "pick_place_train", "--task", "pick_place_test", "--task", sized]
    )  # fmt: skip
    printed = capsys.readouterr().out
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert [r["task"] for r in rows] == (
        ["pick_place_train"] * 3 + ["pick_place_test"] * 3 + [sized] * 3
    )
    sets = (("generated", "train", "pick_place_train"), ("generated", "test", "pick_place_test"))
    for objects, split, task in (*sets, ("generated_sized", "test", sized)):
        sizes = module.object_sizes(pp.object_set(objects, split).table)
        for r in (r for r in rows if r["task"] == task):
            assert float(r["height"]) == pytest.approx(sizes[r["model"]]["height"])
            assert 0.0 <= float(r["h0_floor"]) <= 1.0 and 0 <= int(r["highest"]) <= 3
        assert f"| {task} | all | 3 |" in printed
    assert "| pick_place_test | 256 |" in printed  # the size table covers the whole set
    with pytest.raises(SystemExit):  # not a pick_place task
        module.main([str(folder / "learn" / "reward.pt"), "--agent", str(folder / "learn"),
                     "--task", "point_pick_place_test"])  # fmt: skip


PUBLISHED_REWARD = (
    Path(__file__).parents[1] / "recipes/results/pick_place/reward_drs_learn_seed1_378k.pt"
)


def test_the_published_pick_place_reward_is_reused_on_both_test_sets(tmp_path):
    """The committed learned reward (results.md, seed 1) loads with ``weights_only`` and
    trains a fresh agent on the test objects, as published and at the training sizes."""
    from torchrl_drs import load_reward

    _, meta = load_reward(PUBLISHED_REWARD)
    assert (meta["task_family"], meta["n_stages"], meta["obs_dim"]) == ("pick_place", 3, 47)
    assert meta["steps"] == 378_712
    for objects in ("generated", "generated_sized"):
        run(
            "drs-reuse",
            "task=pick_place_test",
            f"objects={objects}",
            *SMALL,
            f"reward.checkpoint={PUBLISHED_REWARD}",
            "total_steps=400",
            f"hydra.run.dir={tmp_path / objects}",
            timeout=600,
        )
        sampled = [
            float(r["train/sampled_reward"])
            for r in read_metrics(tmp_path / objects)
            if r.get("train/sampled_reward")
        ]
        assert sampled and all(-2 - 1 / 9 - 1e-6 <= x <= -1 for x in sampled)
