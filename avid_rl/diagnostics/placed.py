"""Robot frames with the open gripper placed by IK near the standing cup (no stepping).

A privileged probe set for rung 2's waypoints (``diagnose.waypoint_frames``): random robot
data holds a few hundred frames of the fingers near the cup, so a waypoint's classifier
learns "around the cup, wherever it is" from few examples. These frames are dense there:
the cup stands where the ``default`` setting puts it, and the tcp is placed at an offset
from it, half the frames inside one of the waypoints' windows (taken in turn), the rest
anywhere in the box around the cup. The simulator's state builds and labels them; they
never reach AVID's reward, only rung 2's diagnostic classifiers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from avid_rl import keys

# the tcp's offset from the cup's bottom centre (m): within +-2.5 cm in x the open fingers
# clear the cup's sides (they open along x), +-6 cm in y, from 3 cm up (the pads just over
# the table) to 18 cm up (over the rim: the above_cup window)
NEAR_CUP_LOW = np.array([-0.025, -0.06, 0.03])
NEAR_CUP_HIGH = np.array([0.025, 0.06, 0.18])
SCENE_EVERY = 50  # frames per scene (a new cup place, machine jitter and skin)
SEED_OFFSET = 90_000  # their scenes' seeds: cfg.seed + this, apart from every trial seed set
STATE_KEYS = ("ee_pos", "cup_pos", "cup_upright", "cup_grasped")


def sample_near_cup(rng: np.random.Generator, window: tuple[float, float] | None,
                    radius: float | None = None) -> np.ndarray:
    """An offset in the box; with ``window`` (a height range over the cup's axis), one
    inside it (tcp within ``radius``, default AT_CUP_RADIUS, of the axis and the height in
    the window)."""
    from avid_rl.sim.tasks.reach import AT_CUP_RADIUS

    radius = AT_CUP_RADIUS if radius is None else float(radius)
    while True:
        off = rng.uniform(NEAR_CUP_LOW, NEAR_CUP_HIGH)
        if window is None or (np.hypot(off[0], off[1]) <= radius
                               and window[0] <= off[2] <= window[1]):
            return off


def near_cup_frames(cfg: Any, n: int, seed: int, waypoints: Sequence[str]) -> TensorDict:
    """``n`` frames of the task's robot with the open fingers placed near the standing cup:
    ``pixels`` (uint8) and the ``state`` keys the waypoint labels read (``STATE_KEYS``)."""
    from avid_rl.diagnostics.ladder import waypoint_height, waypoint_radius
    from avid_rl.envs.avid_env import make_env

    if n < 1:
        raise ValueError(f"near_cup_frames needs n >= 1, got {n}")
    windows = [waypoint_height(w) for w in waypoints]
    radius = waypoint_radius(cfg)
    env = make_env(cfg, "robot", setting="default", seed=seed)
    rng = np.random.default_rng(seed)
    size = int(cfg.env.image_size)
    pixels = np.zeros((n, size, size, 3), np.uint8)
    state = {k: np.zeros((n, 3 if k in ("ee_pos", "cup_pos") else 1), np.float32)
             for k in STATE_KEYS}
    composer_env = env.composer_env
    task = composer_env.task
    for i in range(n):
        if i % SCENE_EVERY == 0:
            env.reset()
        physics = composer_env.physics
        cup = task.cup.bottom_pos(physics)
        window = windows[(i // 2) % len(windows)] if i % 2 == 0 else None
        task.embodiment.arm.place_tcp(physics, cup + sample_near_cup(rng, window, radius))
        task.embodiment.arm.set_fingers(physics, task.embodiment.arm.finger_open)
        physics.forward()
        pixels[i] = task.camera.render(physics)
        s = task.privileged_state(physics)
        for k in STATE_KEYS:
            state[k][i] = s[k].reshape(-1)
    env.close()
    return TensorDict({keys.PIXELS: torch.from_numpy(pixels),
                       keys.STATE: TensorDict({k: torch.from_numpy(v)
                                               for k, v in state.items()}, [n])}, [n])
