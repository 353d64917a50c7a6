"""launch/aggregate.py on synthetic run folders: pooling, Wilson intervals, failures kept."""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
from pathlib import Path

import pytest

from avid_rl.learning.evaluate import TrialResult
from avid_rl.runs.results import DataBudget, build_results, write_results

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("aggregate", ROOT / "launch" / "aggregate.py")
agg = importlib.util.module_from_spec(_spec)
sys.modules["aggregate"] = agg  # dataclasses look their module up while the class is built
_spec.loader.exec_module(agg)

ASSUME = {"avid": dict(stage_aware=True, human_obs=True, robot_obs=False, robot_actions=False),
          "bc": dict(stage_aware=False, human_obs=False, robot_obs=True, robot_actions=True)}


def _hydra(folder: Path, method: str, task: str, seed: int, stages: int) -> None:
    (folder / ".hydra").mkdir(parents=True)
    (folder / ".hydra" / "config.yaml").write_text(
        f"seed: {seed}\nmethod:\n  name: {method}\ntask:\n  name: {task}\n"
        f"  num_stages: {stages}\npreset:\n  name: smoke\n")


def _ok_run(folder: Path, method: str, task: str, seed: int, stages: list[int], S: int,
            demo: int = 10) -> None:
    _hydra(folder, method, task, seed, S)
    recs = [TrialResult(i, 100 + i, s, [j < s for j in range(S)], [], 5, False, 0.0)
            for i, s in enumerate(stages)]
    res = build_results(method=method, task=task, preset="smoke", seed=seed, num_stages=S,
                        trials=recs, budget=DataBudget(demo, 20, 3), assumptions=ASSUME[method])
    write_results(folder, res, recs)


@pytest.fixture()
def sweep(tmp_path: Path) -> Path:
    root = tmp_path / "multirun"
    _ok_run(root / "method=bc,seed=0,task=coffee", "bc", "coffee", 0, [3, 3, 1, 0], 3, demo=10)
    _ok_run(root / "method=bc,seed=1,task=coffee", "bc", "coffee", 1, [3, 2, 2, 2], 3, demo=20)
    _ok_run(root / "method=avid,seed=0,task=cup_retrieval", "avid", "cup_retrieval", 0,
            [5, 4, 0], 5)
    # a run whose results say it failed
    failed = root / "method=avid,seed=0,task=coffee"
    _hydra(failed, "avid", "coffee", 0, 3)
    res = build_results(method="avid", task="coffee", preset="smoke", seed=0, num_stages=3,
                        trials=[], budget=DataBudget(), assumptions=ASSUME["avid"],
                        status="failed", error="RuntimeError: out of memory")
    write_results(failed, res, [])
    # a job that died before writing anything
    _hydra(root / "method=bc,seed=0,task=cup_retrieval", "bc", "cup_retrieval", 0, 5)
    # noise the aggregator must not mistake for runs
    (root / "method=bc,seed=0,task=coffee" / "world_model").mkdir()
    (root / "multirun.yaml").write_text("hydra: {}\n")
    return root


def test_finds_every_run_including_failed_and_missing(sweep: Path) -> None:
    runs = {(r.method, r.task, r.seed): r for r in agg.load_runs(sweep)}
    assert len(runs) == 5
    assert runs[("avid", "coffee", 0)].status == "failed"
    assert "out of memory" in runs[("avid", "coffee", 0)].error
    missing = runs[("bc", "cup_retrieval", 0)]
    assert missing.status == "missing" and missing.num_stages == 5


def test_tables_pool_seeds_and_report_failures(sweep: Path, tmp_path: Path) -> None:
    out = tmp_path / "agg"
    summary = agg.aggregate(sweep, out)
    assert summary["runs"] == 5 and summary["failed"] == 2
    rows = list(csv.DictReader((out / "table2.csv").open()))
    bc_coffee = [r for r in rows if r["method"] == "bc" and r["task"] == "coffee"]
    # pooled: stage >= 1 in 7 of 8 trials, >= 2 in 6, >= 3 in 3
    assert [int(r["successes"]) for r in bc_coffee] == [7, 6, 3]
    assert {int(r["trials"]) for r in bc_coffee} == {8}
    lo, hi = agg.wilson_interval(7, 8)
    assert float(bc_coffee[0]["wilson_lo"]) == pytest.approx(lo)
    assert float(bc_coffee[0]["wilson_hi"]) == pytest.approx(hi)
    avid_coffee = [r for r in rows if r["method"] == "avid" and r["task"] == "coffee"]
    assert len(avid_coffee) == 3 and {r["status"] for r in avid_coffee} == {"failed"}
    assert {r["successes"] for r in avid_coffee} == {""}
    bc_cup = [r for r in rows if r["method"] == "bc" and r["task"] == "cup_retrieval"]
    assert len(bc_cup) == 5 and {r["status"] for r in bc_cup} == {"failed"}
    t2 = (out / "table2.md").read_text()
    assert "**failed**" in t2 and "88% (7/8)" in t2
    assert t2.index("AVID (ours)") < t2.index("Behavioral Cloning")  # paper order
    t1 = list(csv.DictReader((out / "table1.csv").open()))
    bc = next(r for r in t1 if r["method"] == "bc" and r["task"] == "coffee")
    assert float(bc["demo"]) == 15.0 and bc["robot_actions"] == "True"
    bc_cup1 = next(r for r in t1 if r["method"] == "bc" and r["task"] == "cup_retrieval")
    assert bc_cup1["demo"] == "" and bc_cup1["runs_failed"] == "1"
    md1 = (out / "table1.md").read_text()
    assert "failed" in md1 and "✓" in md1
    assert (out / "success.png").stat().st_size > 1000
    runs = list(csv.DictReader((out / "runs.csv").open()))
    assert sorted(r["status"] for r in runs) == ["failed", "missing", "ok", "ok", "ok"]
    tables = (out / "tables.md").read_text()
    assert "Failed runs" in tables and "no results.json" in tables


def test_cli_and_bad_folder(sweep: Path, tmp_path: Path, capsys) -> None:
    assert agg.main([str(sweep)]) == 0
    assert (sweep / "aggregate" / "table2.md").is_file()
    assert "2 failed" in capsys.readouterr().out
    assert agg.main([str(sweep), "--strict"]) == 1
    assert agg.main([str(tmp_path / "nope")]) == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    assert agg.main([str(empty)]) == 2


def test_inconsistent_results_count_as_failed(tmp_path: Path) -> None:
    run = tmp_path / "r"
    _ok_run(run, "bc", "coffee", 0, [1, 2], 3)
    res = json.loads((run / "results.json").read_text())
    res["successes"] = [1]
    (run / "results.json").write_text(json.dumps(res))
    (only,) = agg.load_runs(tmp_path)
    assert only.status == "failed" and "stage counts" in only.error


def test_aggregate_refuses_another_protocol(sweep: Path) -> None:
    path = next(sweep.rglob("results.json"))
    res = json.loads(path.read_text())
    res["protocol"] = 1  # written by the old code, with its other success rule
    path.write_text(json.dumps(res))
    with pytest.raises(ValueError, match="another protocol"):
        agg.aggregate(sweep)
