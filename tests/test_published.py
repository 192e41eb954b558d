"""The published comparisons still give their numbers: one row of each, recomputed at a small budget.

Each ``recipes/results/<family>/check.json`` holds a drs-compare command at a small
budget and the ``rows.json`` it gave when the results were published: the table's
values (final success, area under the curve, per-stage reach, the curves) and, per
run, the sums of its training columns (losses, sampled rewards, discriminator
statistics), which move with any change of the numerics. Runs are deterministic on a
CPU (same seed, same numbers, in any process), so the comparison is exact up to the
CSV's printed precision. A failure means the code changed what the published command
gives: re-measure and republish the results (and regenerate check.json), or find the
unintended change.

Float results can differ in their last bits between kinds of CPU (vector instructions,
the math libraries' kernel choice), and an RL run turns those bits into different
numbers. So ``rows`` are the rows of the CPU the results were published on
(``cpu_capability``, where recorded), and ``rows_by_cpu_capability`` may add the rows the
same published command gives on another kind, each recomputed at the commit that
published the check (``measured_at`` in each) to show it is that code's output, not a
later change's. A key is torch's capability (``torch.backends.cpu.get_cpu_capability()``:
``AVX2``, ``AVX512``, ...) or, more narrowly, the capability with the CPU's vendor, family
and model (``"AVX512 AuthenticAMD family 26 model 2"``), which wins over the capability
alone: the published rows (CPU not recorded) come out on neither this project's AVX2
nor its AVX-512 machine, and those two give identical rows to each other, so a
capability alone is not known to fix the rows. The test compares against the rows of
this machine's kind, and fails, naming the kinds it has, where it has none.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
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
    rows, measured_at = _rows_for_this_cpu(check, stored)
    drs_compare(*stored["overrides"], f"hydra.sweep.dir={tmp_path}")
    new = json.loads((tmp_path / "rows.json").read_text())
    diffs = _diff(rows, new)
    assert not diffs, f"{check} (measured at {measured_at}):\n" + "\n".join(diffs[:20])


def _cpu_model() -> str | None:
    """This CPU's vendor, family and model from ``/proc/cpuinfo`` (``None`` off Linux), e.g. ``AuthenticAMD family 26 model 2``."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            break  # the first processor's block
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    if not {"vendor_id", "cpu family", "model"} <= set(fields):
        return None
    return f"{fields['vendor_id']} family {fields['cpu family']} model {fields['model']}"


def _cpu_kinds() -> list[str]:
    """The keys of ``rows_by_cpu_capability`` that fit this CPU, the most specific first.

    A capability alone (``"AVX2"``), or, narrower, the capability with the CPU's vendor,
    family and model (``"AVX512 AuthenticAMD family 26 model 2"``): rows recomputed on one
    CPU model then apply to that model only, not to every CPU of its capability.
    """
    cap = torch.backends.cpu.get_cpu_capability()
    model = _cpu_model()
    return [f"{cap} {model}", cap] if model else [cap]


def _rows_for_this_cpu(check: Path, stored: dict) -> tuple[dict, str]:
    """The stored rows of this CPU's kind, and where they were measured; fails where there are none."""
    cap = torch.backends.cpu.get_cpu_capability()
    extra = stored.get("rows_by_cpu_capability", {})
    for kind in _cpu_kinds():
        if kind in extra:
            return extra[kind]["rows"], f"{extra[kind]['measured_at']}, on an {kind} CPU"
    published = stored.get("cpu_capability")
    if published is not None and published != cap:
        pytest.fail(
            f"{check}: its rows were measured on a CPU of torch capability {published!r}; "
            f"this one is {cap!r}, whose float results differ in their last bits. Run this "
            f"check on a CPU of a kind it has rows for, or add this kind's rows under "
            f"rows_by_cpu_capability.{cap} (the published command's rows.json at the commit "
            "that published the check, on this CPU)."
        )
    kinds = f"; rows for other kinds: {sorted(extra)}" if extra else ""
    return stored["rows"], (
        f"{stored['measured_at']}, on a CPU of capability {published or 'not recorded'}{kinds}"
    )


def test_rows_are_chosen_by_cpu_capability(tmp_path: Path) -> None:
    cap = torch.backends.cpu.get_cpu_capability()
    check = tmp_path / "check.json"
    stored = {"rows": {"a": 1}, "measured_at": "abc"}
    rows, where = _rows_for_this_cpu(check, stored)  # no kind recorded: the rows as stored
    assert (rows, where) == ({"a": 1}, "abc, on a CPU of capability not recorded")
    mine = {cap: {"rows": {"a": 2}, "measured_at": "def"}}
    assert _rows_for_this_cpu(check, {**stored, "rows_by_cpu_capability": mine})[0] == {"a": 2}
    other = {"NOT-" + cap: {"rows": {"a": 3}, "measured_at": "ghi"}}
    rows, where = _rows_for_this_cpu(check, {**stored, "rows_by_cpu_capability": other})
    assert rows == {"a": 1} and where.endswith(f"rows for other kinds: ['NOT-{cap}']")
    with pytest.raises(pytest.fail.Exception, match="rows_by_cpu_capability"):
        _rows_for_this_cpu(check, {**stored, "cpu_capability": "NOT-" + cap})
    # a key naming this CPU's model wins over its capability alone; another model's is passed over
    kinds = _cpu_kinds()
    assert kinds[-1] == cap
    if len(kinds) == 2:
        model = {kinds[0]: {"rows": {"a": 4}, "measured_at": "jkl"}}
        rows, where = _rows_for_this_cpu(
            check, {**stored, "rows_by_cpu_capability": {**mine, **model}}
        )
        assert rows == {"a": 4} and where == f"jkl, on an {kinds[0]} CPU"
        another = {f"{cap} SomeVendor family 0 model 0": {"rows": {"a": 5}, "measured_at": "mno"}}
        assert _rows_for_this_cpu(check, {**stored, "rows_by_cpu_capability": another})[0] == {
            "a": 1
        }
