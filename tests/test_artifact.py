from __future__ import annotations

import importlib
import pickle
import subprocess
import sys
import warnings

import pytest
import torch
from torchrl.envs import TransformedEnv
from walk_env import WalkEnv

import torchrl_drs
import torchrl_drs.artifact
from torchrl_drs import (
    RewardCompatibilityError,
    StageDiscriminator,
    StageIndicatorTransform,
    UnsafePickleError,
    check_compatible,
    import_reference_checkpoint,
    load_reference_demos,
    load_reward,
    save_reward,
    stage_reward,
)

REFERENCE = {  # file stem -> (K, obs_dim)
    "PickAndPlace": (3, 53),
    "TurnFaucet": (2, 51),
    "OpenCabinetDoor": (3, 68),
}
DEMOS = {
    "PickAndPlace": "PickAndPlace_100.pkl",
    "TurnFaucet": "TurnFaucet_100.pkl",
    "OpenCabinetDoor": "OpenCabinetDoor_200.pkl",
}


def test_save_load_roundtrip(tmp_path):
    disc = StageDiscriminator(6, 2)
    disc.trained[0] = True
    path = save_reward(
        tmp_path / "r.pt", disc, indicator_names=["a"], task_family="walk", formulation="drs"
    )
    disc2, meta = load_reward(path)
    assert meta["obs_dim"] == 6 and meta["n_stages"] == 2 and meta["task_family"] == "walk"
    assert "torch" in meta["versions"]
    assert disc2.trained.tolist() == [True, False]
    x = torch.randn(10, 6)
    assert torch.equal(disc.logits(x), disc2.logits(x))
    assert not list(tmp_path.glob(".*tmp"))  # atomic write left no temp file


def test_corrupt_and_foreign_files(tmp_path):
    disc = StageDiscriminator(6, 2)
    good = save_reward(tmp_path / "r.pt", disc)
    truncated = tmp_path / "trunc.pt"
    truncated.write_bytes(good.read_bytes()[:100])
    with pytest.raises(ValueError, match="corrupt or not a torchrl-drs reward"):
        load_reward(truncated)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(2)}, foreign)
    with pytest.raises(ValueError, match="not a torchrl-drs reward artifact"):
        load_reward(foreign)
    with pytest.raises(FileNotFoundError):
        load_reward(tmp_path / "missing.pt")


def test_check_compatible_names_both_sides():
    env = TransformedEnv(WalkEnv(num_envs=2), StageIndicatorTransform({"passed_a": "passed_a"}))
    ok = {
        "obs_dim": 3,
        "n_stages": 2,
        "observation_key": "observation",
        "stage_key": "stage",
        "indicator_names": ["passed_a"],
    }
    check_compatible(ok, env)
    with pytest.raises(RewardCompatibilityError, match="trained on 5 features, the env gives 3"):
        check_compatible({**ok, "obs_dim": 5}, env)
    with pytest.raises(RewardCompatibilityError, match="K=3 stages.*K=2"):
        check_compatible({**ok, "n_stages": 3}, env)
    with pytest.raises(
        RewardCompatibilityError, match=r"indicators \['grasped'\], the env has \['passed_a'\]"
    ):
        check_compatible({**ok, "indicator_names": ["grasped"]}, env)
    with pytest.raises(RewardCompatibilityError, match="observation key 'obs'"):
        check_compatible({**ok, "observation_key": "obs"}, env)
    with pytest.raises(RewardCompatibilityError, match="no stage key"):
        check_compatible({**ok, "obs_dim": 2}, WalkEnv(num_envs=2))


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_reference_checkpoints_and_demos(shared_data, name):
    n_stages, obs_dim = REFERENCE[name]
    disc = import_reference_checkpoint(shared_data / f"{name}.pt", n_stages=n_stages)
    assert disc.obs_dim == obs_dim and disc.trained.all() and disc.done.all()
    with pytest.raises(ValueError, match=f"expected n_stages={n_stages + 1}"):
        import_reference_checkpoint(shared_data / f"{name}.pt", n_stages=n_stages + 1)
    with pytest.raises(ValueError, match="import_reference_checkpoint"):
        load_reward(shared_data / f"{name}.pt")

    demos = load_reference_demos(shared_data / DEMOS[name])
    obs = demos["next", "observation"]
    assert obs.shape[-1] == obs_dim and obs.dtype == torch.float32
    assert demos["episode"].unique().numel() == int(DEMOS[name].split("_")[1].split(".")[0])
    # the designed indicators are the last K-1 dims; they never violate monotonicity
    ind = obs[:, obs_dim - (n_stages - 1) :].round().bool()
    assert set(obs[:, obs_dim - (n_stages - 1) :].unique().tolist()) <= {0.0, 1.0}
    for j in range(1, n_stages - 1):
        assert not (ind[:, j] & ~ind[:, j - 1]).any()
    stage = ind.sum(-1)
    reward = stage_reward(disc, obs, stage).squeeze(-1)
    assert torch.isfinite(reward).all()
    lower = (3 * stage - 1) / (3 * n_stages) - 2
    upper = (3 * stage + 1) / (3 * n_stages) - 2
    # closed band: tanh saturates to +-1 exactly in float32 on some demo states
    assert ((reward >= lower) & (reward <= upper)).all()
    # the reward does depend on the state (trained heads are not constant)
    assert reward[stage == 0].std() > 0


def test_crafted_pickle_is_refused_without_running(tmp_path):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            import os

            return (os.system, (f"touch {marker}",))

    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps([{"observations": [Evil()]}]))
    with pytest.raises(UnsafePickleError, match="posix.system|os.system"):
        load_reference_demos(path)
    assert not marker.exists()
    # object arrays are refused too
    import numpy as np

    obj_arr = tmp_path / "obj.pkl"
    obj_arr.write_bytes(pickle.dumps([{"observations": [np.array([1, "a"], dtype=object)]}]))
    with pytest.raises(UnsafePickleError):
        load_reference_demos(obj_arr)


ARTIFACT_NAMES = [
    "REWARD_FORMAT",
    "RewardCompatibilityError",
    "atomic_torch_save",
    "check_compatible",
    "import_reference_checkpoint",
    "load_reward",
    "save_reward",
]


def test_package_exports_come_from_the_artifact_module():
    for name in ARTIFACT_NAMES:
        if name in torchrl_drs.__all__:
            assert getattr(torchrl_drs, name) is getattr(torchrl_drs.artifact, name)
    assert torchrl_drs.load_reward.__module__ == "torchrl_drs.artifact"
    assert torchrl_drs.RewardCompatibilityError.__module__ == "torchrl_drs.artifact"
    # importing the package (and its trainer-free API) never touches the old path
    code = "import sys, torchrl_drs; sys.exit('torchrl_drs.checkpoint' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], timeout=300).returncode == 0


def test_old_checkpoint_path_still_imports_and_warns():
    sys.modules.pop("torchrl_drs.checkpoint", None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        old = importlib.import_module("torchrl_drs.checkpoint")
    messages = [str(w.message) for w in caught if issubclass(w.category, DeprecationWarning)]
    assert any("renamed torchrl_drs.artifact" in m for m in messages), messages
    assert sorted(old.__all__) == sorted(ARTIFACT_NAMES)
    for name in ARTIFACT_NAMES:
        assert getattr(old, name) is getattr(torchrl_drs.artifact, name)
    # an error raised by the new module is caught under the old name
    with pytest.raises(old.RewardCompatibilityError):
        check_compatible({"obs_dim": 5, "n_stages": 2}, WalkEnv(num_envs=2).observation_spec)
