"""``reach`` (2 stages, no grasp): hover over the cup, then go above the machine's button.

The coffee scene with stages that need no grip: the smaller lab task of the learning test
(``tests/test_learning.py``). It asks whether AVID's whole loop (instruction images, latent
classifiers, latent MPC, Algorithm 1) learns when each stage's goal is where the gripper
is, which the latent records (tcp R^2 ~0.9, ``benchmarks/bench_latent_probe.py``), apart
from what coffee's first stage adds: a grasp, which it does not record.
"""

from __future__ import annotations

import numpy as np

from avid_rl.sim.tasks.coffee import CoffeeTask

OVER_CUP_RADIUS = 0.025  # tcp this close (xy, m) to the cup's axis ...
OVER_CUP_HEIGHT = (0.10, 0.15)  # ... and this high (m) above its bottom: the fingertips at or
#                                 above the 8 cm cup's rim


class ReachTask(CoffeeTask):
    """Hover over the cup, then go above the machine's button (coffee's last stage)."""

    NAME = "reach"
    SETTINGS = ("default", "cup_near_machine")
    STAGE_NAMES = ("over_cup", "above_button")
    FINAL_STAGES = ("above_button",)

    def stage_predicates(self, physics) -> np.ndarray:
        cup = self.cup.bottom_pos(physics)
        ee = self.embodiment.ee_pos(physics)
        lo, hi = OVER_CUP_HEIGHT
        over = bool(np.linalg.norm(ee[:2] - cup[:2]) <= OVER_CUP_RADIUS
                    and lo <= ee[2] - cup[2] <= hi)
        return np.array([over, self._above_button(physics)], dtype=bool)
