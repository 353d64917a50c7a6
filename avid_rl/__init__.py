"""avid_rl: AVID (Smith et al., RSS 2020) as TorchRL components with Hydra configs.

Importing the package fixes two environment facts before anything touches MuJoCo:
headless EGL rendering by default, and torch imported before ``dm_control.composer``
(the other order has segfaulted on some machines). :func:`config_dir` finds the Hydra
configs, for every layer (the CLI, the jobs, the diagnostic ladder, tests).
"""

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

# torch before dm_control (see docstring); isort order is fine here.
import tensordict  # noqa: E402,F401
import torch  # noqa: E402,F401
import torchrl  # noqa: E402,F401

__version__ = "0.1.0"


def config_dir() -> str:
    """The Hydra config folder: ``conf/`` in a checkout, ``avid_rl/conf`` when installed."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "conf", here.parent / "conf"):
        if (candidate / "config.yaml").is_file():
            return str(candidate)
    raise FileNotFoundError(f"avid_rl config folder not found next to {here}")
