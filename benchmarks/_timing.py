"""Timing helpers shared by the benchmark scripts (import as ``from _timing import ...``)."""

from __future__ import annotations

import os
import platform
import statistics
import time

import torch


class OtherLoad:
    """Cores kept busy by *other* processes while timing (from /proc/stat; NaN off Linux).

    A value near 0 means the machine was ours; near 1 on this 2-vCPU machine means
    another job shared it (and, the vCPUs being hyperthreads of about one core,
    slowed even this process's CPU time).
    """

    def __init__(self) -> None:
        self._start = self._read()

    @staticmethod
    def _read() -> tuple[float, float, float] | None:
        try:
            with open("/proc/stat") as f:
                fields = [float(x) for x in f.readline().split()[1:]]
        except OSError:
            return None
        hz = os.sysconf("SC_CLK_TCK")
        busy = (sum(fields[:8]) - fields[3] - fields[4]) / hz  # all but idle and iowait
        own = sum(os.times()[:4])
        return busy, own, time.perf_counter()

    def cores(self) -> float:
        end = self._read()
        if self._start is None or end is None:
            return float("nan")
        (b0, o0, t0), (b1, o1, t1) = self._start, end
        return max(0.0, (b1 - b0) - (o1 - o0)) / max(t1 - t0, 1e-9)


def quartiles(values: list[float]) -> tuple[float, float]:
    if len(values) < 2:
        return values[0], values[0]
    q = statistics.quantiles(values, n=4, method="inclusive")
    return q[0], q[2]


def machine_line() -> str:
    """The first line every script prints: CPU, cores, torch threads, ``OMP_NUM_THREADS`` and torch's version."""
    return (
        f"machine: {platform.processor() or platform.machine()}, os.cpu_count()={os.cpu_count()}, "
        f"torch threads={torch.get_num_threads()}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, "
        f"torch {torch.__version__}"
    )
