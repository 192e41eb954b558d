"""The published comparisons still give their numbers: one row of each, recomputed at a small budget.

Each ``recipes/results/<family>/check.json`` holds a drs-compare command at a small
budget and the ``rows.json`` it gave when the results were published: the table's
values (final success, area under the curve, per-stage reach, the curves) and, per
run, the sums of its training columns (losses, sampled rewards, discriminator
statistics), which move with any change of the numerics. Runs are deterministic on a
CPU (same seed, same numbers, in any process), so the comparison is exact up to the
CSV's printed precision. A failure means the code changed what the published command
gives: re-measure and republish the results (and regenerate check.json), or find the
unintended change. Another CPU model may differ in the last bits of float results and
so fail here: regenerate check.json on the machine that publishes.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from test_compare import drs_compare

RESULTS = Path(__file__).resolve().parents[1] / "recipes" / "results"
CHECKS = sorted(RESULTS.glob("*/check.json"))


def _diff(stored, new, path: str = "") -> list[str]:
    if isinstance(stored, dict):
        if not isinstance(new, dict) or set(stored) != set(new):
            return [
                f"{path}: keys {sorted(stored)} != {sorted(new) if isinstance(new, dict) else new}"
            ]
        return [d for k in stored for d in _diff(stored[k], new[k], f"{path}/{k}")]
    if isinstance(stored, list):
        if not isinstance(new, list) or len(stored) != len(new):
            return [f"{path}: {stored} != {new}"]
        return [
            d
            for i, (a, b) in enumerate(zip(stored, new, strict=True))
            for d in _diff(a, b, f"{path}[{i}]")
        ]
    if isinstance(stored, float) or isinstance(new, float):
        ok = math.isclose(stored, new, rel_tol=1e-6, abs_tol=1e-9)
        return [] if ok else [f"{path}: stored {stored}, now {new}"]
    return [] if stored == new else [f"{path}: stored {stored!r}, now {new!r}"]


def test_there_is_a_published_check() -> None:
    assert CHECKS, f"no check.json under {RESULTS}"


@pytest.mark.slow
@pytest.mark.parametrize("check", CHECKS, ids=[c.parent.name for c in CHECKS])
def test_published_row_is_what_the_code_gives(check: Path, tmp_path: Path) -> None:
    stored = json.loads(check.read_text())
    drs_compare(*stored["overrides"], f"hydra.sweep.dir={tmp_path}")
    new = json.loads((tmp_path / "rows.json").read_text())
    diffs = _diff(stored["rows"], new)
    assert not diffs, f"{check} (measured at {stored['measured_at']}):\n" + "\n".join(diffs[:20])
