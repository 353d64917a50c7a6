"""Intra-op threads from the CPUs this process may really use.

``os.cpu_count()`` counts the machine, not the process: a CPU affinity mask or a cgroup
quota (containers, Slurm, a shared workstation) can leave fewer. Oversubscribing a shared
2-core machine made CycleGAN steps up to 20x slower here. :func:`available_cpus` takes the
smallest of the affinity mask and the cgroup quota; :func:`configure_threads` gives torch
``threads`` (config key ``threads``; ``null`` = the available CPUs that other processes are
not keeping busy right now) divided by the number of jobs a launcher runs side by side
(``AVID_RL_PARALLEL_JOBS``, set by ``launch/sweep.py``).

Why "not busy": ``benchmarks/bench_threads.py`` on this 2-core machine, with one other
CPU-bound process running, measured CycleGAN steps at 2.00 s with 2 threads and 1.11 s
with 1 (the world model 0.61 s vs 0.40 s), while alone 2 threads win (0.62 s vs 1.13 s).
The busy CPUs are sampled once, at start-up, from ``/proc/stat`` (a quarter of a second):
a competitor that starts later is not seen.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

CGROUP_V2 = Path("/sys/fs/cgroup/cpu.max")
CGROUP_V1 = (Path("/sys/fs/cgroup/cpu/cpu.cfs_quota_us"),
             Path("/sys/fs/cgroup/cpu/cpu.cfs_period_us"))
PARALLEL_JOBS_ENV = "AVID_RL_PARALLEL_JOBS"


def cgroup_cpu_limit(v2: Path = CGROUP_V2, v1: tuple[Path, Path] = CGROUP_V1) -> float | None:
    """CPUs the cgroup quota allows (e.g. 1.5), or None when there is no quota."""
    try:
        if v2.is_file():
            quota, period = v2.read_text().split()[:2]
            return None if quota == "max" else int(quota) / int(period)
        if v1[0].is_file() and v1[1].is_file():
            quota = int(v1[0].read_text())
            return None if quota <= 0 else quota / int(v1[1].read_text())
    except (OSError, ValueError):
        return None
    return None


def available_cpus() -> int:
    """CPUs this process may run on: the affinity mask, capped by the cgroup quota."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        cpus = os.cpu_count() or 1
    limit = cgroup_cpu_limit()
    if limit is not None:
        cpus = min(cpus, max(1, math.floor(limit)))
    return max(1, cpus)


PROC_STAT = Path("/proc/stat")


def _cpu_times(stat: Path = PROC_STAT) -> tuple[int, int] | None:
    """(busy, total) jiffies of all CPUs from ``/proc/stat``; None where there is none."""
    try:
        fields = [int(x) for x in stat.read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError, IndexError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    return sum(fields) - idle, sum(fields)


def busy_cpus(sample_s: float = 0.25, stat: Path = PROC_STAT) -> float:
    """How many CPUs other processes keep busy now (machine-wide, sampled for ``sample_s``);
    0 where ``/proc/stat`` is unavailable."""
    import time

    first = _cpu_times(stat)
    if first is None:
        return 0.0
    time.sleep(sample_s)
    second = _cpu_times(stat)
    if second is None or second[1] <= first[1]:
        return 0.0
    busy = (second[0] - first[0]) / (second[1] - first[1])  # fraction of all CPUs
    return busy * (os.cpu_count() or 1)


def thread_share(threads: int | None = None, busy: float | None = None) -> int:
    """Threads for one job: ``threads`` if set, else the available CPUs that are not busy
    (``busy``; sampled now when None) divided by the number of jobs running side by side
    (never below 1)."""
    if threads is not None:
        if int(threads) < 1:
            raise ValueError(f"threads must be >= 1 or null (all available CPUs), got {threads}")
        return int(threads)
    jobs = max(1, int(os.environ.get(PARALLEL_JOBS_ENV, "1") or 1))
    cpus = available_cpus()
    if jobs == 1:  # a sweep's siblings start together: they share by count, not by load
        cpus -= int(round(busy_cpus() if busy is None else busy))
    return max(1, cpus // jobs)


def configure_threads(threads: int | None = None) -> int:
    """Set torch's intra-op threads to :func:`thread_share`; returns the number."""
    import torch

    n = thread_share(threads)
    torch.set_num_threads(n)
    return n
