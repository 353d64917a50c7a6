"""Intra-op threads from the CPUs this process may really use.

``os.cpu_count()`` counts the machine, not the process: a CPU affinity mask or a cgroup
quota (containers, Slurm, a shared workstation) can leave fewer. Oversubscribing a shared
2-core machine made CycleGAN steps up to 20x slower here. :func:`available_cpus` takes the
smallest of the affinity mask and the cgroup quota; :func:`configure_threads` gives torch
``threads`` (config key ``threads``; ``null`` = all available) divided by the number of
jobs a launcher runs side by side (``AVID_RL_PARALLEL_JOBS``, set by ``launch/sweep.py``).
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


def thread_share(threads: int | None = None) -> int:
    """Threads for one job: ``threads`` if set, else the available CPUs divided by the
    number of jobs running side by side (never below 1)."""
    if threads is not None:
        if int(threads) < 1:
            raise ValueError(f"threads must be >= 1 or null (all available CPUs), got {threads}")
        return int(threads)
    jobs = int(os.environ.get(PARALLEL_JOBS_ENV, "1") or 1)
    return max(1, available_cpus() // max(1, jobs))


def configure_threads(threads: int | None = None) -> int:
    """Set torch's intra-op threads to :func:`thread_share`; returns the number."""
    import torch

    n = thread_share(threads)
    torch.set_num_threads(n)
    return n
