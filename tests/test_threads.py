"""Threads come from the CPUs the process may use (affinity, cgroup quota), shared by jobs."""

from __future__ import annotations

from pathlib import Path

import pytest

from avid_rl import threads


def test_cgroup_quota_is_read(tmp_path: Path) -> None:
    v2 = tmp_path / "cpu.max"
    v2.write_text("150000 100000\n")
    assert threads.cgroup_cpu_limit(v2=v2) == 1.5
    v2.write_text("max 100000\n")
    assert threads.cgroup_cpu_limit(v2=v2) is None
    quota, period = tmp_path / "q", tmp_path / "p"
    quota.write_text("-1")
    period.write_text("100000")
    assert threads.cgroup_cpu_limit(v2=tmp_path / "none", v1=(quota, period)) is None
    quota.write_text("200000")
    assert threads.cgroup_cpu_limit(v2=tmp_path / "none", v1=(quota, period)) == 2.0


def test_share_follows_quota_and_parallel_jobs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: set(range(8)))
    monkeypatch.setattr(threads, "cgroup_cpu_limit", lambda: 3.5)
    assert threads.available_cpus() == 3  # the quota caps the affinity mask
    monkeypatch.setenv(threads.PARALLEL_JOBS_ENV, "2")
    assert threads.thread_share() == 1
    monkeypatch.setenv(threads.PARALLEL_JOBS_ENV, "1")
    assert threads.thread_share() == 3
    assert threads.thread_share(5) == 5  # an explicit threads= wins
    with pytest.raises(ValueError, match="threads"):
        threads.thread_share(0)
