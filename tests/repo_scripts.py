"""Loads a script of the repository's ``benchmarks/`` or ``recipes/`` (folders, not packages) as a module, for tests."""

from __future__ import annotations

import csv
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[1]


def load_script(folder: str, name: str) -> ModuleType:
    """``<folder>/<name>.py`` as a module; the folder stays on ``sys.path`` (scripts import their siblings, some lazily)."""
    path = REPO / folder
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
    spec = importlib.util.spec_from_file_location(name, path / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def computed_rows(path: Path) -> list[dict[str, str]]:
    """A run's ``metrics.csv`` without its timing columns: what the run computed, to compare two runs."""
    with path.open() as f:
        return [
            {k: v for k, v in r.items() if not k.startswith("time/")} for r in csv.DictReader(f)
        ]
