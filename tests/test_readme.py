"""The README's code runs as written: every Python block; every drs-learn / drs-reuse / drs-compare line composes."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_module

from torchrl_drs.trainer import validate_config

README = Path(__file__).resolve().parents[1] / "README.md"
TEXT = README.read_text()


def _blocks(lang: str) -> list[str]:
    # fenced blocks, also indented ones (inside list items)
    pattern = re.compile(rf"^( *)```{lang}\n(.*?)^\1```", re.S | re.M)
    out = []
    for indent, body in pattern.findall(TEXT):
        out.append("\n".join(line[len(indent) :] for line in body.splitlines()))
    return out


PYTHON = _blocks("python")
COMMANDS = [
    line.strip()
    for block in _blocks("bash")
    for line in block.replace("\\\n", " ").splitlines()
    if re.match(r"\s*(\.venv/bin/)?drs-(learn|reuse)\b", line)
]


#: drs-compare lines, and scripts/main.sh lines (= drs-compare experiment=main + their arguments)
COMPARE_COMMANDS = [
    line.strip()
    for block in _blocks("bash")
    for line in block.replace("\\\n", " ").splitlines()
    if re.match(r"\s*((\.venv/bin/)?drs-compare(?![-\w])|bash scripts/main\.sh\b)", line)
]


def test_the_readme_has_code_to_check() -> None:
    assert len(PYTHON) >= 2 and len(COMMANDS) >= 6 and len(COMPARE_COMMANDS) >= 5


@pytest.mark.parametrize("index", range(len(PYTHON)))
def test_python_block_runs_as_written(index: int, tmp_path: Path) -> None:
    script = tmp_path / "block.py"
    script.write_text(PYTHON[index])
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, f"README block {index}:\n{PYTHON[index]}\n{proc.stderr[-3000:]}"


@pytest.mark.parametrize("index", range(len(_blocks("yaml"))))
def test_yaml_block_parses(index: int) -> None:
    assert isinstance(yaml.safe_load(_blocks("yaml")[index]), dict)


@pytest.mark.parametrize("command", COMMANDS)
def test_command_line_composes_and_validates(command: str, tmp_path: Path) -> None:
    words = shlex.split(command.split("#", 1)[0])
    app = "learn" if words[0].endswith("drs-learn") else "reuse"
    existing = tmp_path / "exists.pt"
    existing.write_bytes(b"")
    overrides = []
    for word in words[1:]:
        if word == "-m" or word.startswith(("hydra.", "hydra/", "resume=")):
            continue  # sweeps and Hydra's own settings: checked by Hydra at launch
        key, _, value = word.partition("=")
        if key in ("reward.checkpoint", "demos"):
            value = str(existing)  # placeholder paths (outputs/learn/.../reward.pt)
        overrides.append(f"{key}={value.split(',')[0]}")  # a sweep's first value
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose(app, overrides=overrides)
    validate_config(cfg)


@pytest.mark.parametrize("command", COMPARE_COMMANDS)
def test_compare_line_composes_every_run_it_would_launch(command: str, tmp_path: Path) -> None:
    """A drs-compare line: its config composes, and so does each job's learn / reuse run."""
    from omegaconf import OmegaConf

    from torchrl_drs.builders import learns_reward
    from torchrl_drs.comparison import phase_overrides

    words = shlex.split(command.split("#", 1)[0])
    words = ["experiment=main", *words[2:]] if words[0] == "bash" else words[1:]
    overrides, sweeps = [], {}
    for word in words:
        if word.startswith(("hydra.", "hydra/")):
            continue  # the launcher and the sweep folder: checked by Hydra at launch
        key, _, value = word.partition("=")
        if "," in value and not value.startswith("["):
            sweeps[key] = value.split(",")
            value = sweeps[key][0]
        overrides.append(f"{key}={value}")
    with initialize_config_module("torchrl_drs.conf", version_base=None):
        cfg = compose("compare", overrides=overrides, return_hydra_config=True)
        params = dict(cfg.hydra.sweeper.params)
        rewards = sweeps.get("rewards") or str(params["rewards"]).split(",")
        OmegaConf.resolve(cfg)
        cfg = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
        assert not OmegaConf.missing_keys(cfg), OmegaConf.missing_keys(cfg)
        for reward in rewards:
            common = dict(
                reward=reward,
                seed=int(cfg.seed),
                algo=cfg.agent,
                eval_every=cfg.eval.every,
                eval_episodes=cfg.eval.episodes,
                log_every=cfg.log_every,
                checkpoints=cfg.checkpoints,
            )
            learn = phase_overrides(
                "learn",
                task=cfg.tasks.train,
                steps=cfg.learn.steps,
                extra=[*cfg.overrides, *cfg.learn.overrides],
                **common,
            )
            base = compose("learn", overrides=[f"task={cfg.tasks.train}", f"reward={reward}"])
            if learns_reward(base):
                validate_config(compose("learn", overrides=learn))
            for variant in cfg.variants:
                reuse = phase_overrides(
                    "reuse",
                    task=cfg.tasks[variant],
                    steps=cfg.reuse.steps,
                    extra=[*cfg.overrides, *cfg.reuse.overrides],
                    **common,
                )
                if learns_reward(base):
                    (tmp_path / "reward.pt").write_bytes(b"")  # the learning run's artifact
                    reuse.append(f"reward.checkpoint={tmp_path / 'reward.pt'}")
                validate_config(
                    compose("reuse", overrides=[o for o in reuse if "device=" not in o])
                )
