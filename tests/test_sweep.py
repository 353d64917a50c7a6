"""The comparison sweep end to end: launch/sweep.py under submitit's local executor.

Real collection (smoke preset, both tasks) through the pipeline's cached collect phase,
each method as a separate job, then Tables I and II from the run folders. Every method of
Table II runs on the simulated lab in one of the two sweeps: the submitit sweep (both
tasks) or the Ray-against-basic one (coffee); on the toy env each has its own contract
(test_methods.py).
"""

from __future__ import annotations

import csv
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("sweep", ROOT / "launch" / "sweep.py")
sweep = importlib.util.module_from_spec(_spec)
sys.modules["sweep"] = sweep
_spec.loader.exec_module(sweep)

# The submitit sweep's methods (AVID runs the pipeline end to end) and the Ray sweep's:
# together every method of Tables I and II, without twelve jobs sharing two cores.
SWEEP_METHODS = ["avid", "bc", "pixel_space", "tcn"]
RAY_METHODS = ["bco", "full_video"]


def test_the_two_sweeps_cover_every_method() -> None:
    assert sorted(SWEEP_METHODS + RAY_METHODS) == sorted(sweep.METHODS)


def test_commands_cover_the_grid(tmp_path: Path) -> None:
    pre, multi = sweep.build_commands(["bc", "tcn"], ["coffee", "cup_retrieval"], ["0", "1"],
                                      "smoke", "submitit_local", tmp_path, ["device=cpu"])
    assert "method=bc,tcn" in multi and "task=coffee,cup_retrieval" in multi
    assert "seed=0,1" in multi and "+launcher=submitit_local" in multi
    assert f"hydra.sweep.dir={tmp_path}" in multi and multi[-1] == "device=cpu"
    assert "++method.raise_errors=false" in multi
    collect = [c for c in pre if "job=warm" in c]
    assert len(collect) == 4  # once per task and seed, before the parallel jobs
    try:
        sweep.build_commands(["bogus"], ["coffee"], ["0"], "smoke", "basic", tmp_path, [])
    except ValueError as err:
        assert "bogus" in str(err)
    else:
        raise AssertionError("unknown method accepted")


@pytest.fixture(scope="module")
def sweep_cache(tmp_path_factory) -> Path:
    """One pipeline cache for the module's sweeps: its entries are keyed by their inputs,
    so the Ray sweep reuses the coffee phases the submitit sweep warmed."""
    return tmp_path_factory.mktemp("sweep_cache")


def test_smoke_sweep_submitit_local(tmp_path: Path, sweep_cache: Path) -> None:
    env = dict(os.environ, AVID_RL_CACHE=str(sweep_cache), OMP_NUM_THREADS="1")
    out = tmp_path / "sweep"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "launch" / "sweep.py"), "--methods",
         ",".join(SWEEP_METHODS), "--tasks", "coffee,cup_retrieval", "--seeds", "0",
         "--preset", "smoke", "--launcher", "submitit_local", "--sweep-dir", str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    agg = out / "aggregate"
    for name in ("table1.md", "table2.md", "table1.csv", "table2.csv", "runs.csv",
                 "success.png"):
        assert (agg / name).is_file(), name
    runs = list(csv.DictReader((agg / "runs.csv").open()))
    assert sorted(r["method"] for r in runs) == sorted(SWEEP_METHODS * 2)
    assert {r["status"] for r in runs} == {"ok"}, runs
    rows = list(csv.DictReader((agg / "table2.csv").open()))
    assert len(rows) == (3 + 5) * len(SWEEP_METHODS)  # coffee 3 + cup retrieval 5 stages
    assert {int(r["trials"]) for r in rows} == {2}
    t1 = {r["method"]: r for r in csv.DictReader((agg / "table1.csv").open())}
    assert t1["bc"]["robot_actions"] == "True" and float(t1["bc"]["pretraining"]) == 0
    assert float(t1["pixel_space"]["online"]) == 0 and t1["pixel_space"]["stage_aware"] == "True"
    assert "Behavioral Cloning" in (agg / "table2.md").read_text()


def _sweep(out: Path, launcher: str, cache: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, AVID_RL_CACHE=str(cache), OMP_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, str(ROOT / "launch" / "sweep.py"), "--methods", ",".join(RAY_METHODS),
         "--tasks", "coffee", "--seeds", "0", "--preset", "smoke", "--launcher", launcher,
         "--sweep-dir", str(out)], cwd=ROOT, env=env, capture_output=True, text=True,
        timeout=900)


def test_two_job_sweep_on_a_local_ray_cluster_matches_the_basic_launcher(
        tmp_path: Path, sweep_cache: Path) -> None:
    """Two smoke jobs as Ray tasks on a Ray started for the test (local, no network);
    Table II and the runs aggregate exactly as the same jobs under Hydra's basic launcher."""
    cache = sweep_cache
    ray_run = _sweep(tmp_path / "ray", "ray", cache)
    assert ray_run.returncode == 0, ray_run.stdout[-3000:] + ray_run.stderr[-3000:]
    assert "2 jobs as Ray tasks" in ray_run.stdout
    basic = _sweep(tmp_path / "basic", "basic", cache)
    assert basic.returncode == 0, basic.stdout[-3000:] + basic.stderr[-3000:]

    def table(root: Path, name: str, drop: tuple[str, ...] = ()) -> list[dict]:
        rows = list(csv.DictReader((root / "aggregate" / name).open()))
        return sorted(({k: v for k, v in r.items() if k not in drop} for r in rows),
                      key=lambda r: sorted(r.items()))

    assert table(tmp_path / "ray", "table2.csv") == table(tmp_path / "basic", "table2.csv")
    drop = ("folder", "wall_time_s", "run_dir", "path")
    ray_runs = table(tmp_path / "ray", "runs.csv", drop)
    assert sorted(r["method"] for r in ray_runs) == RAY_METHODS
    assert {r["status"] for r in ray_runs} == {"ok"}
    assert ray_runs == table(tmp_path / "basic", "runs.csv", drop)
