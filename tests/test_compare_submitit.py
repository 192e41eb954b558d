"""drs-compare sweeps through hydra-submitit-launcher's ``submitit_local`` (the local twin of ``submitit_slurm``).

Real submitit: each job runs in its own process under submitit's job controller, its
output in ``<sweep>/.submitit/<job id>/``. The slow test lets submitit's own timeout
signal (SIGUSR2, what SLURM sends before a time limit) hit a running job: the trainer
checkpoints, the job hands the stop to submitit, which requeues it, and the requeued
job resumes from that checkpoint and finishes.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest

pytest.importorskip("hydra_plugins.hydra_submitit_launcher", reason="pip install -e '.[dev]'")

from test_compare import NAV_TINY, drs_compare  # noqa: E402

NAV_TINY = [a for a in NAV_TINY if not a.startswith("hydra.launcher.")]  # joblib's keys


def _logs(sweep: Path, suffix: str) -> dict[str, str]:
    """Job folder -> its submitit log text (``.out`` or ``.err``), by the job's printed name."""
    out = {}
    for log in sorted((sweep / ".submitit").glob(f"*/*_log.{suffix}")):
        out[log.parent.name] = log.read_text()
    return out


def test_submitit_local_sweep_of_two_jobs(tmp_path):
    drs_compare(
        *NAV_TINY,
        "rewards=sparse,stage_offset",
        "hydra/launcher=submitit_local",
        f"hydra.sweep.dir={tmp_path}",
    )
    logs = _logs(tmp_path, "out")
    assert len(logs) == 2, sorted(logs)  # two submitit jobs, each in its own process
    text = "\n".join(logs.values())
    assert "[drs-compare] sparse-seed0: test/success_rate" in text
    assert "[drs-compare] stage_offset-seed0: test/success_rate" in text
    for job in ("sparse-seed0", "stage_offset-seed0"):
        done = json.loads((tmp_path / job / "reuse-test" / "done.json").read_text())
        assert done["step"] >= 1000
    results = (tmp_path / "results.md").read_text()  # the report ran in the launching process
    assert "| sparse | " in results and "| stage_offset | " in results
    assert "hydra/launcher=submitit_local" in results


@pytest.mark.slow
def test_submitit_timeout_checkpoints_requeues_and_resumes(tmp_path):
    """submitit_local's timeout signal mid-run: checkpoint, requeue, resume from that step."""
    steps = 60_000  # ~40 s of SAC at ~1500 env steps/s: past the signal at 30 s
    drs_compare(
        *("rewards=stage_offset", "seed=0", f"reuse.steps={steps}", "eval.every=20000"),
        *("eval.episodes=8", "log_every=5000", "pictures=false"),
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=1",  # submitit_local signals 30 s before the limit
        "+hydra.launcher.max_num_timeout=5",
        f"hydra.sweep.dir={tmp_path}",
        timeout=900,
    )
    (err,) = _logs(tmp_path, "err").values()
    (out,) = _logs(tmp_path, "out").values()
    stopped = [int(s) for s in re.findall(r"checkpoint at step (\d+) \(SIGUSR2\)", err)]
    assert stopped, f"the job finished before submitit's signal; raise reuse.steps\n{err[-2000:]}"
    assert err.count("Caught signal SIGUSR2") == len(stopped)  # submitit's handler, after ours
    resumed = [int(s) for s in re.findall(r"resumed from \S+ at env step (\d+)", out)]
    assert resumed == stopped, (stopped, resumed)  # each requeue resumed the signal's checkpoint
    run = tmp_path / "stage_offset-seed0" / "reuse-test"
    assert json.loads((run / "done.json").read_text())["step"] >= steps
    with (run / "metrics.csv").open() as f:
        evals = [int(r["step"]) for r in csv.DictReader(f) if r.get("eval/success_rate")]
    assert evals[-1] >= steps and all(a <= b for a, b in zip(evals, evals[1:], strict=False))
    assert (tmp_path / "results.md").is_file()
