"""Task families: one declaration per family, read by configs, checks, the CLI and the envs."""

from __future__ import annotations

import importlib
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.utils import instantiate

from torchrl_drs.envs import TaskFamily, family_names, get_family, register_family
from torchrl_drs.trainer import ConfigError, validate_config

REPO = Path(__file__).resolve().parents[1]
TASK_CONFIGS = sorted(p.stem for p in (REPO / "conf" / "task").glob("*.yaml"))
FAMILIES = [
    "halfcheetah",
    "navigation",
    "open_cabinet_door",
    "pick_cube",
    "pick_place",
    "point_pick_place",
    "turn_faucet",
]


def _task(name: str, *overrides: str):
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        return compose("learn", overrides=[f"task={name}", *overrides])


def test_every_family_module_is_found_by_name() -> None:
    assert set(FAMILIES) <= set(family_names())
    for name in FAMILIES:
        fam = get_family(name)
        assert fam.name == name and fam.stage_names[-1] == "success"
        assert fam.n_stages == len(fam.indicators) + 1


@pytest.mark.parametrize("task", TASK_CONFIGS)
def test_task_configs_read_their_family(task: str) -> None:
    cfg = _task(task)
    fam = get_family(cfg.task.family)
    assert dict(cfg.task.indicators) == dict(fam.indicators)
    assert list(cfg.task.indicators) == list(fam.indicators)  # stage order kept
    assert cfg.task.success_key == fam.success_key and cfg.task.horizon == fam.horizon
    if fam.env_id is not None:
        assert cfg.task.env.env_id == fam.env_id
        assert cfg.task.env.control_mode == fam.control_mode
    else:
        assert cfg.task.env._target_ == fam.env_target
    validate_config(cfg)


@pytest.mark.parametrize(
    "task", [t for t in TASK_CONFIGS if not t.startswith(("navigation", "point", "halfcheetah"))]
)
def test_shipped_maniskill_configs_build_and_step_with_cuda_present(task: str, monkeypatch) -> None:
    # device=cpu on a CUDA machine: the simulator follows `device` (physx_cpu), so the
    # configs' CPU-only options (reconfiguration_freq) work as shipped; and the family's
    # indicators agree with the env's evaluate() (every key it reads is in the output)
    import torch

    from torchrl_drs.trainer import make_env

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    cfg = _task(task, "device=cpu")
    env = make_env(cfg, num_envs=2, seed=0)
    try:
        assert env.base_env.sim_backend == "physx_cpu"
        get_family(cfg.task.family).check_info_keys(env.base_env.observation_spec.keys())
        td = env.rand_step(env.reset())
        assert td["next", "stage"].shape == (2, 1)
    finally:
        env.close()


@pytest.mark.parametrize("family", ["halfcheetah", "navigation", "point_pick_place"])
def test_toy_env_reports_every_key_the_family_reads(family: str) -> None:
    cfg = _task(f"{family}_test")
    env = instantiate(cfg.task.env, num_envs=2, seed=0, reward_mode="sparse")
    keys = set(env.reset().keys()) | set(env.rand_step(env.reset()).get("next").keys())
    get_family(family).check_info_keys(keys)


def test_indicators_that_differ_from_the_family_are_refused() -> None:
    cfg = _task("point_pick_place_train", "task.indicators={grasped: is_grasped}")
    with pytest.raises(ConfigError, match="task.indicators.*task family 'point_pick_place'"):
        validate_config(cfg)


def test_model_set_options_are_checked_against_the_family() -> None:
    with pytest.raises(ConfigError, match="objects= applies to task families with an object set"):
        validate_config(_task("turn_faucet_train", "objects=generated"))
    with pytest.raises(ConfigError, match="task.env.faucets.*one of \\['generated', 'partnet'\\]"):
        validate_config(_task("turn_faucet_train", "task.env.faucets=ycb"))
    validate_config(_task("pick_place_train", "objects=ycb"))  # a choice of this family


def test_unknown_family_is_a_clear_config_error() -> None:
    cfg = _task("point_pick_place_train", "task.family=pick_plase")
    with pytest.raises(ConfigError, match="task.family.*Did you mean 'pick_place'"):
        validate_config(cfg)


def test_a_family_of_ones_own_registers_and_configs_read_it() -> None:
    from omegaconf import OmegaConf

    fam = register_family(
        TaskFamily(
            "my_walk",
            {"halfway": "is_halfway"},
            horizon=30,
            env_target="torchrl_drs.envs.toy.point_pick_place.PointPickPlaceEnv",
        ),
        replace=True,
    )
    assert get_family("my_walk") is fam
    cfg = OmegaConf.create({"task": {"family": "my_walk", "horizon": "${family:horizon}"}})
    assert cfg.task.horizon == 30
    with pytest.raises(ValueError, match="already registered"):
        register_family(TaskFamily("my_walk", {}, env_target="other.Env"))
    with pytest.raises(ValueError, match="success key 'success' is also a stage indicator"):
        TaskFamily("bad", {"done": "success"})


def test_flat_layout_module_paths_still_import() -> None:
    for old, new in [
        ("torchrl_drs.envs.navigation", "torchrl_drs.envs.toy.navigation"),
        ("torchrl_drs.envs.vulkan", "torchrl_drs.envs.maniskill.vulkan"),
    ]:
        sys.modules.pop(old, None)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            module = importlib.import_module(old)
        assert module is importlib.import_module(new)
        assert any(issubclass(w.category, DeprecationWarning) for w in caught)


def test_drs_demos_reads_the_registry(tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("drs-demos")
    out = tmp_path / "d.pt"
    proc = subprocess.run(
        [str(exe), "point_pick_place", "--num", "3", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    import torch

    assert int(torch.load(out, weights_only=True)["episode"].max()) == 2
    proc = subprocess.run([str(exe), "pick_plase"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "Did you mean 'pick_place'" in proc.stderr
    proc = subprocess.run([str(exe), "navigation"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "no scripted demonstrator" in proc.stderr


@pytest.mark.parametrize("task", ["pick_place_test", "turn_faucet_train", "open_cabinet_door_test"])
def test_shipped_set_configs_pick_reconfiguration_by_device(task: str) -> None:
    # a CPU env reconfigures on its own resets; a GPU env cannot on partial resets
    assert _task(task, "device=cpu").task.env.reconfiguration_freq == 4
    assert _task(task, "device=cuda").task.env.reconfiguration_freq == 0
    # ...so on the GPU all episodes are cut every 2000 batch steps for new models
    assert _task(task, "device=cpu").task.env.reconfigure_every == 0
    assert _task(task, "device=cuda").task.env.reconfigure_every == 2000
    assert (
        _task(task, "device=cuda", "task.env.reconfiguration_freq=2").task.env.reconfiguration_freq
        == 2
    )


@pytest.mark.parametrize(
    "flag, kwargs",
    [
        (["--action-noise", "0.3"], {"action_noise": 0.3}),
        (["--reward-mode", "normalized_dense"], {"reward_mode": "normalized_dense"}),
    ],
)
def test_demo_options_a_family_writer_lacks_are_refused_not_ignored(
    tmp_path: Path, capsys, flag: list[str], kwargs: dict
) -> None:
    from torchrl_drs.cli import demos

    with pytest.raises(SystemExit) as err:
        demos(["point_pick_place", "--num", "2", *flag, "--out", str(tmp_path / "x.pt")])
    assert err.value.code == 2 and f"{flag[0]}: task family" in capsys.readouterr().err
    with pytest.raises(ValueError, match="own writer"):
        get_family("point_pick_place").make_demos(2, tmp_path / "d.pt", **kwargs)
    assert not (tmp_path / "d.pt").exists() and not (tmp_path / "x.pt").exists()
