"""``reach`` (2 stages, no grasp): fingers around the cup, then above the machine's button.

The coffee scene with stages that need no grip, for the ladder and for a learning test on
a smaller lab task. It asks whether AVID's whole loop (instruction images, latent
classifiers, latent MPC, Algorithm 1) learns when the goal is where the gripper is, which
the latent records roughly (tcp R^2 ~0.9, ``benchmarks/bench_latent_probe.py``). It leaves
out what coffee's first stage adds, a grasp, which the latent does not record. Measured in
docs/diagnose.md.
"""

from __future__ import annotations

import numpy as np

from avid_rl.sim.tasks.base import UPRIGHT_COS
from avid_rl.sim.tasks.coffee import CoffeeTask

AT_CUP_RADIUS = 0.02  # tcp this close (xy, m) to the upright cup's axis: 2 cm slack per finger
AT_CUP_HEIGHT = (0.03, 0.08)  # ... and this high (m) above its bottom (the 8 cm cup), i.e.
#                               the open fingers around it: coffee's grasp pose, no grasp


class ReachTask(CoffeeTask):
    """The fingers around the upright cup (coffee's grasp pose, without the grasp), then
    above the machine's button (coffee's last stage)."""

    NAME = "reach"
    SETTINGS = ("default", "cup_near_machine", "arm_low")
    OPT_IN_SETTINGS = ("arm_low",)
    STAGE_NAMES = ("at_cup", "above_button")
    FINAL_STAGES = ("above_button",)

    def stage_predicates(self, physics) -> np.ndarray:
        cup = self.cup.bottom_pos(physics)
        ee = self.embodiment.ee_pos(physics)
        lo, hi = AT_CUP_HEIGHT
        at_cup = bool(np.linalg.norm(ee[:2] - cup[:2]) <= AT_CUP_RADIUS
                      and lo <= ee[2] - cup[2] <= hi
                      and self.cup.axis_up(physics) >= UPRIGHT_COS)
        return np.array([at_cup, self._above_button(physics)], dtype=bool)
