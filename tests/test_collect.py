"""Data collection: bad input fails before anything is written; a dataset round trip."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from avid_rl import config_dir, keys
from avid_rl.data import FrameDataset
from avid_rl.data.collect import collect_all


def smoke(*overrides: str):
    with initialize_config_dir(config_dir(), version_base="1.3"):
        return compose("config", overrides=["preset=smoke", *overrides])


def test_output_path_that_is_a_file_is_named(tmp_path: Path) -> None:
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("x")
    with pytest.raises(PermissionError, match="not_a_folder"):
        collect_all(smoke(), blocker / "data")


@pytest.mark.parametrize("overrides,match", [
    (["data.robot_random.settings=[cup_on_moon]"], "cup_on_moon"),
    (["data.human_demos.episodes=0"], "human_demos.episodes"),
])
def test_bad_budgets_and_settings_fail_before_writing(tmp_path: Path, overrides, match) -> None:
    out = tmp_path / "data"
    with pytest.raises(ValueError, match=match):
        collect_all(smoke(*overrides), out)
    assert not any(out.iterdir())


def test_unknown_dataset_name(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="robot_dreams"):
        collect_all(smoke(), tmp_path, which=["robot_dreams"])


def test_robot_random_cycles_settings_and_stores_uint8(tmp_path: Path) -> None:
    results = collect_all(smoke("data.robot_random.episodes=4"), tmp_path, which=["robot_random"])
    ds = FrameDataset.load(results["robot_random"].path)
    assert ds.frames.get(keys.PIXELS).dtype == torch.uint8
    assert ds.meta["settings"][0] != ds.meta["settings"][1]  # one setting change: two segments
    assert (results["robot_random"].path / "preview.png").is_file()
    assert (results["robot_random"].path / "preview.gif").is_file()
    assert len(ds) == 4 * 11 and int(ds.frames.get(keys.EPISODE).max()) == 3
