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
ABOVE_CUP_HEIGHT = (0.11, 0.17)  # tcp this high (m) above the cup's bottom: the finger pads
#                               0.6-6.6 cm over its rim, where the scripted demos stop
#                               before coming down (the ladder's above_cup waypoint)


def fingers_at_cup(ee: np.ndarray, cup: np.ndarray, upright: np.ndarray,
                   height: tuple[float, float] = AT_CUP_HEIGHT,
                   radius: float = AT_CUP_RADIUS) -> np.ndarray:
    """``reach``'s stage 1 from quantities, element-wise over leading axes: the tcp ``ee``
    ``[..., 3]`` within ``radius`` (AT_CUP_RADIUS) of the axis of the cup standing at
    ``cup`` (its bottom, ``[..., 3]``) and ``height`` (AT_CUP_HEIGHT) above it, the cup upright
    (``upright``: the cosine of its axis to vertical, ``[...]``). The one place this
    predicate is written: the task, the sim planner's predicted states and the ladder's
    waypoint labels read it (the ladder's ``above_cup`` with ABOVE_CUP_HEIGHT; its
    ``diagnose.waypoint_radius`` widens the window for a gripper that clears more)."""
    ee, cup, upright = np.asarray(ee), np.asarray(cup), np.asarray(upright)
    lo, hi = height
    rel_z = ee[..., 2] - cup[..., 2]
    return ((np.linalg.norm(ee[..., :2] - cup[..., :2], axis=-1) <= radius)
            & (rel_z >= lo) & (rel_z <= hi) & (upright >= UPRIGHT_COS))


class ReachTask(CoffeeTask):
    """The fingers around the upright cup (coffee's grasp pose, without the grasp), then
    above the machine's button (coffee's last stage)."""

    NAME = "reach"
    SETTINGS = ("default", "cup_near_machine", "arm_low")
    OPT_IN_SETTINGS = ("arm_low",)
    STAGE_NAMES = ("at_cup", "above_button")
    FINAL_STAGES = ("above_button",)

    def stage_predicates(self, physics) -> np.ndarray:
        at_cup = bool(fingers_at_cup(self.embodiment.ee_pos(physics),
                                     self.cup.bottom_pos(physics), self.cup.axis_up(physics)))
        return np.array([at_cup, self._above_button(physics)], dtype=bool)
