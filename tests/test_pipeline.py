"""The whole main job at the smoke preset, end to end, and its phase cache."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from avid_rl import config_dir
from avid_rl.jobs import run_job
from avid_rl.runs.phases import PHASE_INPUTS, phase_key


def smoke_cfg(tmp: Path, *overrides: str):
    with initialize_config_dir(config_dir(), version_base="1.3"):
        return compose("config", overrides=["preset=smoke", f"cache_dir={tmp / 'cache'}",
                                            f"run_dir={tmp / 'run'}", *overrides])


def test_smoke_main_job_end_to_end(tmp_path: Path) -> None:
    cfg = smoke_cfg(tmp_path)
    out = run_job(cfg)
    run = tmp_path / "run"
    report = Path(out["report"])
    assert report == run / "report.md" and report.is_file()
    assert "AVID report: coffee" in report.read_text()
    results = json.loads((run / "results.json").read_text())
    assert results["status"] == "ok" and results["num_stages"] == 3
    assert len(results["success_rate"]) == 3 and results["trials"] == 2
    assert results["images"]["online"] > 0
    assert (run / "eval" / "trials.csv").is_file() and (run / "eval" / "feedback.png").is_file()
    for phase in ("collect", "translator", "instructions", "world_model", "classifiers"):
        (folder,) = (tmp_path / "cache" / phase).iterdir()
        assert (folder / "done.json").is_file(), phase
    # A second run reuses every cached phase: nothing is recollected or retrained.
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").rglob("done.json")}
    run_job(cfg)
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    # job=evaluate with algorithm.eval.out: a second look that leaves the run's own alone
    own = {p: p.stat().st_mtime_ns for p in (run / "results.json", run / "report.md",
                                             run / "eval" / "eval.json")}
    again = run_job(smoke_cfg(tmp_path, "job=evaluate", "algorithm.eval.trials=3",
                              f"algorithm.eval.out={tmp_path / 'second'}",
                              "algorithm.eval.planner.action_repeat=2"))
    second = json.loads((tmp_path / "second" / "eval.json").read_text())
    assert second["n_trials"] == 3
    # each eval.json says which planner made it: the second look planned at action repeat 2
    first = json.loads((run / "eval" / "eval.json").read_text())
    assert first["settings"]["planner"]["action_repeat"] == 1
    assert second["settings"]["planner"]["action_repeat"] == 2
    assert second["settings"]["planner"]["horizon"] == first["settings"]["planner"]["horizon"]
    assert len(again["success_rate"]) == 3
    assert {p: p.stat().st_mtime_ns for p in own} == own
    # ... and in another lab (a stricter predicate): only beside eval.out, and said so
    other_lab = ("job=evaluate", "algorithm.eval.trials=1",
                 "+algorithm.eval.task_sim.final_stage=pressed")
    with pytest.raises(ValueError, match="task_sim needs algorithm.eval.out"):
        run_job(smoke_cfg(tmp_path, *other_lab))
    run_job(smoke_cfg(tmp_path, *other_lab, f"algorithm.eval.out={tmp_path / 'pressed'}"))
    pressed = json.loads((tmp_path / "pressed" / "eval.json").read_text())
    assert pressed["settings"]["task_sim"] == {"final_stage": "pressed"}
    assert "task_sim" not in first["settings"]
    assert {p: p.stat().st_mtime_ns for p in own} == own


def test_phase_keys_follow_their_inputs(tmp_path: Path) -> None:
    base = smoke_cfg(tmp_path)
    other_planner = smoke_cfg(tmp_path, "planner=random")
    other_model = smoke_cfg(tmp_path, "world_model.build.latent_dim=4")
    for phase in ("collect", "translator", "world_model", "classifiers"):
        assert phase_key(base, PHASE_INPUTS[phase]) == phase_key(other_planner,
                                                                 PHASE_INPUTS[phase])
    assert phase_key(base, PHASE_INPUTS["world_model"]) != phase_key(
        other_model, PHASE_INPUTS["world_model"])
    assert phase_key(base, PHASE_INPUTS["translator"]) == phase_key(
        other_model, PHASE_INPUTS["translator"])


def test_options_at_their_off_value_leave_the_cache_keys_as_before(tmp_path: Path) -> None:
    """Adding an off-by-default option must not retrain every cached world model."""
    base = smoke_cfg(tmp_path)
    wm = PHASE_INPUTS["world_model"]
    without = OmegaConf.to_container(base, resolve=False)
    del without["world_model"]["build"]["proprio_dim"]
    del without["world_model"]["build"]["proprio_head"]
    del without["world_model"]["build"]["ensemble"]
    for key in ("proprio", "proprio_keys", "refit_steps", "refit_horizon", "refit_batch_size",
                "refit_lr"):
        del without["world_model"]["train"][key]
    del without["data"]["robot_random"]["grip_switch"]
    assert phase_key(base, wm) == phase_key(OmegaConf.create(without), wm)
    sticky = smoke_cfg(tmp_path, "data.robot_random.grip_switch=0.05")
    assert phase_key(sticky, PHASE_INPUTS["collect"]) != phase_key(base, PHASE_INPUTS["collect"])
    horizon_only = smoke_cfg(tmp_path, "world_model.train.refit_horizon=4")
    assert phase_key(horizon_only, wm) == phase_key(base, wm)  # a no-op while refit is off
    refit = smoke_cfg(tmp_path, "world_model.train.refit_steps=10")
    assert phase_key(refit, wm) != phase_key(base, wm)
    ensemble = smoke_cfg(tmp_path, "world_model.train.refit_steps=10",
                         "world_model.build.ensemble=2")
    assert phase_key(ensemble, wm) != phase_key(refit, wm)
    keys_only = smoke_cfg(tmp_path, "world_model.train.proprio_keys=[grip]")
    assert phase_key(keys_only, wm) == phase_key(base, wm)  # a no-op while proprio is off
    on = smoke_cfg(tmp_path, "world_model.build.proprio_dim=4", "world_model.train.proprio=1")
    assert phase_key(on, wm) != phase_key(base, wm)
    on_grip = smoke_cfg(tmp_path, "world_model.build.proprio_dim=4",
                        "world_model.train.proprio=1", "world_model.train.proprio_keys=[grip]")
    assert phase_key(on_grip, wm) != phase_key(on, wm)
    tied = smoke_cfg(tmp_path, "world_model.build.proprio_dim=4",
                     "world_model.build.proprio_head=latent", "world_model.train.proprio=1")
    assert phase_key(tied, wm) != phase_key(on, wm)
    oracle, tr = smoke_cfg(tmp_path, "translator=oracle"), PHASE_INPUTS["translator"]
    no_shadows = OmegaConf.to_container(oracle, resolve=False)
    del no_shadows["translator"]["build"]["shadows"]
    assert phase_key(oracle, tr) == phase_key(OmegaConf.create(no_shadows), tr)
    probe = smoke_cfg(tmp_path, "translator=oracle", "+task.sim.camera_fovy=20")
    assert phase_key(probe, tr) != phase_key(oracle, tr)
    cl = PHASE_INPUTS["classifiers"]
    no_reward = OmegaConf.to_container(base, resolve=False)
    del no_reward["classifier"]["build"]["reward"]
    assert phase_key(base, cl) == phase_key(OmegaConf.create(no_reward), cl)
    no_marks = OmegaConf.to_container(base, resolve=False)
    del no_marks["instructions"]  # the section of the instruction marks, added later
    for phase in ("instructions", "classifiers"):
        assert phase_key(base, PHASE_INPUTS[phase]) == phase_key(OmegaConf.create(no_marks),
                                                                 PHASE_INPUTS[phase])
    delayed = smoke_cfg(tmp_path, "instructions.delay=2")
    assert phase_key(delayed, cl) != phase_key(base, cl)
    assert phase_key(delayed, wm) == phase_key(base, wm)  # the model never reads the marks


def test_unknown_job_is_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="teleport"):
        run_job(smoke_cfg(tmp_path, "job=teleport"))


def test_phase_keys_change_with_the_lab_version(tmp_path: Path, monkeypatch) -> None:
    import avid_rl.sim

    cfg = smoke_cfg(tmp_path)
    before = phase_key(cfg, PHASE_INPUTS["collect"])
    monkeypatch.setattr(avid_rl.sim, "SIM_VERSION", avid_rl.sim.SIM_VERSION + 1)
    assert phase_key(cfg, PHASE_INPUTS["collect"]) != before  # old recordings not reused


def test_a_failed_phase_leaves_no_empty_folder(tmp_path: Path) -> None:
    from avid_rl.runs.phases import Phase

    phase = Phase(smoke_cfg(tmp_path), "collect")

    def fail(out: Path) -> dict:
        raise RuntimeError("the camera fell off")

    with pytest.raises(RuntimeError, match="camera"):
        phase.ensure(fail)
    assert not phase.dir.exists()

    def fail_after_a_checkpoint(out: Path) -> dict:
        (out / "checkpoint.pt").write_bytes(b"x")
        raise RuntimeError("killed mid-training")

    with pytest.raises(RuntimeError):
        phase.ensure(fail_after_a_checkpoint)
    # nothing under the real name; the checkpoint waits in the partial folder for the rerun
    assert not phase.dir.exists() and not phase.done
    assert (phase.partial / "checkpoint.pt").is_file()

    def resume(out: Path) -> dict:
        assert (out / "checkpoint.pt").is_file()  # the rerun works where the last one stopped
        (out / "result.txt").write_text("done")
        return {"result": str(out / "result.txt")}

    summary = phase.ensure(resume)
    assert phase.done and not phase.partial.exists()
    assert summary["result"] == str(phase.dir / "result.txt")  # paths follow the rename
    assert (phase.dir / "result.txt").read_text() == "done"
