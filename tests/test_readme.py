"""The README's code runs as written: every Python block, and every drs-learn / drs-reuse line composes."""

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


def test_the_readme_has_code_to_check() -> None:
    assert len(PYTHON) >= 2 and len(COMMANDS) >= 6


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
