"""Fail fast: every bad value anywhere in the config is refused before any work is done."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from avid_rl import config_dir
from avid_rl.jobs import run_job
from avid_rl.validate import ConfigError


def _cfg(tmp: Path, *overrides: str):
    with initialize_config_dir(config_dir(), version_base="1.3"):
        return compose("config", overrides=["preset=smoke", f"cache_dir={tmp / 'cache'}",
                                            f"run_dir={tmp / 'run'}", *overrides])


@pytest.mark.parametrize("overrides, match", [
    (["world_model.build.latent_dim=-3"], "world_model.build"),
    (["planner.horizon=0"], "horizon"),
    (["planner.num_candidates=1"], "num_elites"),
    (["oracle=noisy", "oracle.p=1.5"], "p must be in"),
    (["classifier.build.hidden=[-4]"], "classifier.build"),
    (["algorithm.alpha=2"], "alpha"),
    (["classifier.train.approach_decay=0"], "approach_decay"),
    (["classifier.train.approach_scale=0"], "approach_scale"),
    (["classifier.train.hold_positives=-1"], "hold_positives"),
    (["classifier.build.other_positives_as_negatives=soft"], "other_positives_as_negatives"),
    (["instructions.delay=-2"], "instructions.delay"),
    (["world_model.train.refit_steps=-5"], "refit_steps"),
    (["world_model.train.refit_horizon=0"], "refit_horizon"),
    (["world_model.build.ensemble=2"], "needs world_model.train.refit_steps > 0"),
    (["world_model.build.ensemble=-1", "world_model.train.refit_steps=5"], "ensemble must be"),
    (["planner.ensemble_pessimism=1"], "needs a world model with an ensemble"),
    (["planner.ensemble_pessimism=-1", "world_model.build.ensemble=2",
      "world_model.train.refit_steps=5"], "ensemble_pessimism must be"),
    (["+world_model.train.stepz=3"], "stepz"),
    (["instructions.delay=1.5"], "instructions.delay"),
    (["instructions.delay=[1,2]"], "one value per stage"),
    (["instructions.delay=[1,-2,0]"], "instructions.delay"),
    (["algorithm.stop_at=[first,twice]"], "one rule per stage"),
    (["algorithm.stop_at=[first,twice,top]"], "stop_at must be one of"),
    (["planner.action_high=[1,1]"], "action_high must be a number or 4 numbers"),
    (["data.robot_random.episodes=0"], "data.robot_random.episodes"),
    (["env.image_size=0"], "env.image_size"),
    (["data.robot_random.settings=[default,teleported]"], "teleported"),
    (["data.robot_random.grip_switch=0"], "data.robot_random.grip_switch"),
    (["data.robot_random.grip_switch=often"], "got 'often'"),
    (["+task.sim.camera_pitch=90"], "camera_pitch"),
    (["+task.sim.camera_fovy=2"], "camera_fovy"),
    (["+task.sim.camera_target=[0,0]"], "camera_target"),
    (["task=cup_retrieval", "+task.sim.handle_rgba=[0,2,0]"], "handle_rgba"),
    (["oracle=keyboard"], "terminal"),  # pytest's stdin is not a terminal
    (["job=teleport"], "teleport"),
    (["algorithm.eval.planner.action_repeat=0"], "algorithm.eval.planner"),
    (["++algorithm.eval.planner.horizn=3"], "horizn"),
])
def test_bad_values_fail_before_any_work_whatever_the_job(tmp_path: Path, overrides: list[str],
                                                          match: str) -> None:
    cfg = _cfg(tmp_path, "job=collect", *overrides)  # collect reads none of these sections
    start = time.perf_counter()
    with pytest.raises(ConfigError, match=match):
        run_job(cfg)
    assert time.perf_counter() - start < 30  # no data collected, nothing trained
    assert not (tmp_path / "cache").exists() and not (tmp_path / "run").exists()


def test_read_only_cache_folder_is_named(tmp_path: Path) -> None:
    if os.geteuid() == 0:  # root writes anywhere: use a path that cannot be a folder
        (tmp_path / "file").write_text("")
        cache = tmp_path / "file" / "cache"
    else:
        cache = tmp_path / "ro"
        cache.mkdir()
        cache.chmod(0o500)
    with pytest.raises(ConfigError, match="cache_dir"):
        run_job(_cfg(tmp_path, "job=collect", f"cache_dir={cache}"))


def test_cli_prints_one_clear_message_and_exits_2(tmp_path: Path) -> None:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("HYDRA_FULL_ERROR", None)
    out = subprocess.run([sys.executable, "-m", "avid_rl.cli", "preset=smoke", "job=collect",
                          f"cache_dir={tmp_path / 'cache'}", f"run_dir={tmp_path / 'run'}",
                          "planner.horizon=0"], capture_output=True, text=True, env=env,
                         timeout=300, stdin=subprocess.DEVNULL)
    assert out.returncode == 2
    assert "avid-rl: error: bad planner config" in out.stderr and "horizon" in out.stderr
    assert "Traceback" not in out.stderr and "Error executing job" not in out.stderr


def test_bad_thread_count_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="threads"):
        run_job(_cfg(tmp_path, "job=collect", "threads=0"))


def test_a_run_folder_is_not_resumed_under_other_settings(tmp_path: Path) -> None:
    """run_dir's checkpoint holds what its config trained: a rerun there with another
    classifier is refused by name before any work, a longer budget or another evaluation
    resumes, and the folder is left as it was."""
    from avid_rl.files import CHECKPOINT
    from avid_rl.jobs import RUN_CONFIG, check_resumable

    train = tmp_path / "run" / "train"
    check_resumable(_cfg(tmp_path), train)  # a fresh folder: its settings are written
    saved = (train / RUN_CONFIG).read_text()
    (train / CHECKPOINT).write_bytes(b"a checkpoint")
    check_resumable(_cfg(tmp_path, "algorithm.eval.trials=3", "algorithm.budget.images=99"),
                    train)
    with pytest.raises(ConfigError, match="classifier.build.hidden"):
        check_resumable(_cfg(tmp_path, "classifier.build.hidden=[8]"), train)
    assert (train / RUN_CONFIG).read_text() == saved
    assert (train / CHECKPOINT).read_bytes() == b"a checkpoint"
    # a folder saved before an option existed resumes while the option is off, not when on
    old = json.loads(saved)
    del old["algorithm.stop_at"]
    (train / RUN_CONFIG).write_text(json.dumps(old))
    check_resumable(_cfg(tmp_path), train)
    with pytest.raises(ConfigError, match="algorithm.stop_at"):
        check_resumable(_cfg(tmp_path, "algorithm.stop_at=peak"), train)
    (train / CHECKPOINT).unlink()  # no checkpoint: nothing to resume, any settings go
    check_resumable(_cfg(tmp_path, "classifier.build.hidden=[8]"), train)
