"""Shared fixtures: a small real batched env and the location of the shared reference data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

os.environ.setdefault("OMP_NUM_THREADS", "1")
torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = (
    Path(os.environ.get("TORCHRL_DRS_SHARED", REPO.parent / "shared")) / "data" / "drs-official"
)


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"reference data folder {SHARED_DATA} is absent (set TORCHRL_DRS_SHARED)")
    return SHARED_DATA
