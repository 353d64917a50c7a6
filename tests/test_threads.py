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
    assert threads.thread_share(busy=0.0) == 3
    assert threads.thread_share(5) == 5  # an explicit threads= wins
    with pytest.raises(ValueError, match="threads"):
        threads.thread_share(0)


def test_busy_cpus_leave_their_share_to_others(monkeypatch: pytest.MonkeyPatch) -> None:
    """Beside another CPU-bound process, one thread fewer (benchmarks/bench_threads.py:
    2 threads beside a competitor ran CycleGAN steps 1.8x slower than 1 thread)."""
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0, 1})
    monkeypatch.setattr(threads, "cgroup_cpu_limit", lambda: None)
    monkeypatch.delenv(threads.PARALLEL_JOBS_ENV, raising=False)
    monkeypatch.setattr(threads.os, "cpu_count", lambda: 2)
    samples = iter([(1000, 4000), (1000 + 100, 4000 + 200)])  # half of both CPUs busy
    monkeypatch.setattr(threads, "_cpu_times", lambda stat=None: next(samples))
    assert threads.busy_cpus(sample_s=0.0) == pytest.approx(1.0)
    assert threads.thread_share(busy=1.0) == 1
    assert threads.thread_share(busy=0.2) == 2
    assert threads.thread_share(busy=5.0) == 1  # never below one thread
    monkeypatch.setenv(threads.PARALLEL_JOBS_ENV, "2")  # a sweep's siblings: by count
    assert threads.thread_share(busy=1.0) == 1


def test_proc_stat_is_parsed(tmp_path: Path) -> None:
    stat = tmp_path / "stat"
    stat.write_text("cpu  100 0 50 800 50 0 0 0 0 0\ncpu0 50 0 25 400 25 0 0 0 0 0\n")
    assert threads._cpu_times(stat) == (150, 1000)  # busy = all - idle - iowait
    assert threads._cpu_times(tmp_path / "missing") is None
    assert threads.busy_cpus(sample_s=0.0, stat=tmp_path / "missing") == 0.0
