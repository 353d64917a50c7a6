"""The package ships its Hydra configs, so a non-editable install can run the main job."""

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_wheel_contains_every_config(tmp_path: Path) -> None:
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         str(ROOT), "-w", str(tmp_path)],
        check=True, capture_output=True,
    )
    (wheel,) = tmp_path.glob("avid_rl-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"avid_rl/conf/{p.relative_to(ROOT / 'conf').as_posix()}"
                for p in (ROOT / "conf").rglob("*.yaml")}
    assert expected and expected <= names, sorted(expected - names)
    assert "avid_rl/cli.py" in names


def test_config_dir_is_found() -> None:
    from avid_rl import config_dir

    assert (Path(config_dir()) / "config.yaml").is_file()
