"""kill -9 the real main job (smoke preset, in a subprocess) and rerun the same command: the
run finishes exactly as an uninterrupted one does, wherever the kill lands (inside an
Algorithm-1 attempt, during a retraining, during evaluation)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# A budget long enough for several attempts and retrainings at smoke sizes.
OVERRIDES = ["preset=smoke", "algorithm.budget.images=60", "algorithm.retrain.every=1",
             "algorithm.eval.trials=3", "threads=1"]


def command(cache: Path, run: Path) -> list[str]:
    return [sys.executable, "-m", "avid_rl.cli", *OVERRIDES, f"cache_dir={cache}",
            f"run_dir={run}"]


def environ() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": os.environ.get("MUJOCO_GL",
                                                                            "egl")}


def outcome(run: Path) -> dict:
    """Everything a run decides (not its wall times)."""
    results = json.loads((run / "results.json").read_text())
    for key in ("wall_time_s", "created", "config", "extra"):
        results.pop(key, None)

    def lines(name: str) -> list[dict]:
        rows = [json.loads(x) for x in (run / "train" / name).read_text().splitlines()]
        return [{k: v for k, v in r.items() if k not in ("time", "wall_s")} for r in rows]

    return {"results": results, "attempts": lines("attempts.jsonl"),
            "queries": lines("queries.jsonl"),
            "trials": (run / "eval" / "trials.csv").read_text().splitlines()[0:1] + [
                ",".join(r.split(",")[:-1]) for r in
                (run / "eval" / "trials.csv").read_text().splitlines()[1:]]}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, dict]:
    """One uninterrupted run; it also fills the phase cache the killed runs share."""
    base = tmp_path_factory.mktemp("kill")
    cache, run = base / "cache", base / "ref"
    proc = subprocess.run(command(cache, run), env=environ(), capture_output=True, text=True,
                          timeout=600, cwd=base)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = outcome(run)
    assert len(out["attempts"]) >= 4, "the budget should allow several attempts"
    return cache, out


def attempts_at_least(n: int) -> Callable[[Path], bool]:
    def ready(run: Path) -> bool:
        log = run / "train" / "attempts.jsonl"
        return log.is_file() and len(log.read_text().splitlines()) >= n
    return ready


def retraining(run: Path) -> bool:
    return (run / "train" / "retrain").is_dir()


def evaluating(run: Path) -> bool:
    return (run / "eval").is_dir()


@pytest.mark.parametrize("when", [attempts_at_least(2), retraining, evaluating],
                         ids=["inside-algorithm-1", "during-a-retraining", "during-evaluation"])
def test_kill_9_then_rerun_equals_uninterrupted(tmp_path: Path, reference, when) -> None:
    cache, expected = reference
    run = tmp_path / "run"
    proc = subprocess.Popen(command(cache, run), env=environ(), cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while not when(run) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the run finished before the kill point"
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(timeout=60) == -signal.SIGKILL
    assert not (run / "results.json").exists()
    again = subprocess.run(command(cache, run), env=environ(), capture_output=True, text=True,
                           timeout=600, cwd=tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    assert outcome(run) == expected
