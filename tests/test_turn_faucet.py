"""The turn-faucet family on real ManiSkill3 (CPU): generated faucets, stages, recipes."""

from __future__ import annotations

import json

import gymnasium as gym
import pytest
import torch

from torchrl_drs.envs.maniskill.assets.faucets import generate_faucet_set

tf = pytest.importorskip(
    "torchrl_drs.envs.maniskill.tasks.turn_faucet"
)  # imports ManiSkill (Vulkan set up)

from test_pick_place import learn_then_reuse  # noqa: E402


def _files(folder):
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def test_generated_faucets_are_deterministic_and_disjoint(tmp_path):
    train = generate_faucet_set("train", root=tmp_path / "a")
    assert _files(train) == _files(generate_faucet_set("train", root=tmp_path / "b"))
    test = generate_faucet_set("test", root=tmp_path / "a")
    t_train = json.loads((train / "info_faucet_train.json").read_text())
    t_test = json.loads((test / "info_faucet_train.json").read_text())
    assert len(t_train) == 10 and len(t_test) == 50 and not set(t_train) & set(t_test)
    urdfs = lambda d: {p.read_bytes() for p in d.rglob("*.urdf")}  # noqa: E731
    assert not urdfs(train) & urdfs(test)
    styles = {m["design"]["style"] for m in t_test.values()}
    axes = {m["design"]["axis"] for m in t_test.values()}
    assert styles == {"lever", "cross", "T"} and axes == {"vertical", "horizontal", "tilted"}


def _env(split: str, model_ids=None, reward_mode: str = "sparse"):
    return gym.make(
        tf.ENV_ID,
        num_envs=1,
        obs_mode="state",
        control_mode="pd_ee_delta_pose",
        render_backend="none",
        sim_backend="physx_cpu",
        split=split,
        model_ids=model_ids,
        reward_mode=reward_mode,
    )


def _turn(env, steps: int = 60):
    from torchrl_drs import stage_index

    base = env.unwrapped
    _, info = env.reset(seed=0)
    tf.turn_by_force(base)
    first, stages, rewards = {}, [], []
    for t in range(steps):
        _, reward, terminated, _, info = env.step(torch.zeros(1, 7))
        ind = torch.tensor([bool(info["handle_moving"][0]), bool(info["success"][0])])
        stages.append(int(stage_index(ind)))
        rewards.append(float(reward[0]))
        for k in ("handle_moving", "success"):
            if bool(info[k][0]) and k not in first:
                first[k] = t
        if terminated[0]:
            break
    return first, stages, rewards


def _every_faucet_reaches_its_target(split: str):
    from torchrl_drs.envs.maniskill.tasks.turn_faucet import faucet_set

    table, _ = faucet_set("generated", split)
    for model_id in table:
        env = _env(split, [model_id])
        first, stages, _ = _turn(env)
        env.close()
        assert "success" in first, (model_id, first)
        assert first["handle_moving"] < first["success"] and stages[-1] == 2, (model_id, first)


def test_every_training_faucet_turns_to_its_target_by_force():
    _every_faucet_reaches_its_target("train")


@pytest.mark.slow
def test_every_test_faucet_turns_to_its_target_by_force():
    _every_faucet_reaches_its_target("test")


def test_dense_comparator_grows_as_the_handle_turns():
    env = _env("train", ["faucet-train-000"], reward_mode="normalized_dense")
    first, _, rewards = _turn(env)
    env.close()
    assert all(0 <= r <= 1 for r in rewards)
    assert (
        rewards[-1] == 1.0 and rewards[first["handle_moving"] + 1] < rewards[first["success"] - 1]
    )


def test_faucet_set_errors(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="faucets must be one of"):
        tf.faucet_set("shapenet", "train")
    import mani_skill

    monkeypatch.setattr(mani_skill, "ASSET_DIR", tmp_path)
    with pytest.raises(FileNotFoundError, match="partnet_mobility_faucet"):
        tf.faucet_set("partnet", "test")
    with pytest.raises(ValueError, match="model_ids"):
        _env("train", ["not-a-faucet"])


def test_observation_holds_the_handle_fingers_and_speed():
    env = _env("train", ["faucet-train-001"])
    base = env.unwrapped
    env.reset(seed=0)
    extra = base._get_obs_extra(base.get_info())
    assert {"handle_pos", "left_finger_pos", "right_finger_pos", "handle_speed"} <= set(extra)
    assert torch.allclose(extra["handle_pos"], base.handle_pos)
    env.close()


def test_learn_then_reuse_on_test_faucets(tmp_path):
    _, rows, meta, sampled = learn_then_reuse(tmp_path, "turn_faucet")
    assert {"train/reach_moving", "eval/success_rate", "disc/accuracy_head0"} <= set(rows[0])
    assert meta["n_stages"] == 2 and meta["indicator_names"] == ["moving"]
    assert sampled and all(-2 - 1 / 6 - 1e-6 <= x <= -1 for x in sampled)  # K=2 band


def test_scripted_demos_record_and_convert(tmp_path):
    from torchrl_drs.demos import load_maniskill_demos

    path = tmp_path / "turn_faucet_train.h5"
    stats = tf.FAMILY.make_demos(1, path, verbose=False)
    assert stats["demos"] == 1 and 0 < stats["success_rate"] <= 1
    td = load_maniskill_demos(path, tf.FAMILY.indicators)
    assert td["next", "stage"][-1].item() == 2 and td["next", "success"][-1].item()
    # the one indicator column is "moving or succeeded" (the monotone closure)
    assert torch.equal(
        td["next", "observation"][:, -1], (td["next", "stage"].squeeze(-1) >= 1).float()
    )
    with pytest.raises(ValueError, match="generated faucets"):
        tf.FAMILY.make_demos(1, tmp_path / "x.h5", faucets="partnet")


def test_episode_init_is_maniskills_on_the_cpu_and_indexes_scenes_on_partial_resets(monkeypatch):
    from mani_skill.envs.tasks.tabletop.turn_faucet import TurnFaucetEnv

    env = _env("train")
    base = env.unwrapped
    ours = [env.reset(seed=s)[0].clone() for s in (0, 1, 2)]
    monkeypatch.setattr(
        tf.TurnFaucetSetEnv, "_initialize_episode", TurnFaucetEnv._initialize_episode
    )
    theirs = [env.reset(seed=s)[0].clone() for s in (0, 1, 2)]
    assert all(torch.equal(a, b) for a, b in zip(ours, theirs, strict=True))  # same episodes
    monkeypatch.undo()

    # a partial reset of scene 0 among 4 (the GPU case), per-scene tensors stretched to 4 rows
    base.model_offsets = base.model_offsets.repeat(4, 1)
    base.target_link_pos = torch.full((4, 3), 7.0)
    base.target_joint_axis = torch.full((4, 3), 7.0)
    env_idx = torch.tensor([0])
    with pytest.raises(RuntimeError):  # ManiSkill 3.0.1's own: [1] batch vs [4] offsets
        TurnFaucetEnv._initialize_episode(base, env_idx, {})
    base.target_link_pos = torch.full((4, 3), 7.0)
    tf.TurnFaucetSetEnv._initialize_episode(base, env_idx, {})
    assert (base.target_link_pos[1:] == 7.0).all() and (base.target_joint_axis[1:] == 7.0).all()
    assert not (base.target_link_pos[0] == 7.0).any()
    env.close()


def test_a_stratified_recording_that_runs_out_says_which_successes_it_left_out(tmp_path):
    # faucet-train-009 (a lever on a vertical axis) is the script's easiest design and
    # faucet-train-001 (a cross on a horizontal axis) one it never solves: with a quota
    # of one demo each, the lever's later successes are left out and the set cannot fill
    ids = ["faucet-train-009", "faucet-train-001"]
    with pytest.raises(RuntimeError) as err:
        tf.FAMILY.make_demos(
            2, tmp_path / "d.h5", verbose=False, model_ids=ids, stratify=True, max_attempts=8
        )
    message = str(err.value)
    assert "only 1 of 2" in message and "quota of 1 demos (stratify)" in message
    assert "{'faucet-train-009': " in message and "['faucet-train-001']" in message
    assert "--no-stratify" in message
    assert not list(tmp_path.glob("*.h5")) and not list(tmp_path.glob(".*partial*"))
