"""The simulated AVID lab: dm_control composer arena, Sawyer, human arm, props, tasks.

``make_composer_env(task, embodiment, setting, ...)`` is the entry point (see
docs/architecture.md "Simulator" and docs/sim.md).
"""

import avid_rl  # noqa: F401  (sets MUJOCO_GL and the torch-before-dm_control order)
from avid_rl.sim.tasks import (
    DEFAULT_WORKSPACE_HIGH,
    DEFAULT_WORKSPACE_LOW,
    EMBODIMENTS,
    TASK_NAMES,
    AvidTask,
    CoffeeTask,
    CupRetrievalTask,
    make_composer_env,
    settings_for,
)

__all__ = [
    "DEFAULT_WORKSPACE_HIGH",
    "DEFAULT_WORKSPACE_LOW",
    "EMBODIMENTS",
    "TASK_NAMES",
    "AvidTask",
    "CoffeeTask",
    "CupRetrievalTask",
    "make_composer_env",
    "settings_for",
]
