"""The simulated AVID lab: dm_control composer arena, Sawyer, human arm, props, tasks.

``make_composer_env(task, embodiment, setting, ...)`` is the entry point (see
docs/architecture.md "Simulator" and docs/sim.md).
"""

import os

# Mesa llvmpipe renders on the calling thread: a 64x64 frame is too small for its worker
# threads to pay for their hand-offs (on the shared 2-core machine CPU time per step was
# about the same or lower, and wall time no worse). Mesa reads it when the first GL
# context is made, so it is set before any rendering; export it to override.
os.environ.setdefault("LP_NUM_THREADS", "0")

# Bump whenever what the lab renders or simulates changes (camera, arm, props, physics):
# every cached phase's key includes it, so data recorded in an older lab is never reused.
# 1: the first lab; 2: per-task camera framing, human arm from the robot's side;
# 3: magenta visual sleeves on the fingers (the latent could not see the grip);
# 4: cup retrieval's stage 3 needs the drawer still open (stored stage labels change).
SIM_VERSION = 4

import avid_rl  # noqa: E402,F401  (sets MUJOCO_GL and the torch-before-dm_control order)
from avid_rl.sim.tasks import (  # noqa: E402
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
    "SIM_VERSION",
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
