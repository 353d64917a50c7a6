"""``coffee`` (3 stages): pick up the cup, put it upright in the machine's slot, go to (or
press) the button."""

from __future__ import annotations

import numpy as np

from avid_rl.sim.props import CUP_GRASP_HEIGHT, CUP_HEIGHT, CUP_RADIUS, CoffeeMachine
from avid_rl.sim.sawyer import FINGER_OPEN, PAD_BELOW_TCP
from avid_rl.sim.tasks.base import MACHINE_POS, AvidTask, _check_choice

ARM_LOW_XY = 0.06  # m: how far from the cup's axis (per axis) ``arm_low`` starts the tcp
ARM_LOW_Z = (0.04, 0.14)  # m: ... and how high
AROUND_CUP_XY = 0.008  # m: ``gripper_around_cup``'s tcp offset from the cup's axis (per axis)
AROUND_CUP_Z = (-0.012, 0.012)  # m: ... and from the grasp height
BESIDE_CUP_GAP = (0.025, 0.06)  # m: ``grip_beside_cup``'s tcp distance from the cup's side
BESIDE_CUP_Z = (-0.01, 0.03)  # m: ... and its height from the grasp height
OVER_CUP_XY = 0.03  # m: ``grip_over_cup``'s tcp offset from the cup's axis (per axis)
OVER_CUP_Z = (0.01, 0.1)  # m: ... and the finger pads' height above the cup's rim
OVER_SLOT_XY = 0.04  # m: ``cup_over_slot``'s held cup's axis offset from the slot (per axis)
OVER_SLOT_Z = (0.005, 0.06)  # m: ... and its bottom's height above the tray


class CoffeeTask(AvidTask):
    """Pick up the cup, put it upright in the machine's slot, go to (or press) the button."""

    NAME = "coffee"
    SETTINGS = ("default", "cup_in_gripper", "cup_in_machine", "cup_near_machine", "arm_low",
                "gripper_around_cup", "grip_beside_cup", "grip_over_cup", "hover_over_cup",
                "cup_over_slot", "empty_at_slot")
    OPT_IN_SETTINGS = ("arm_low", "gripper_around_cup", "grip_beside_cup", "grip_over_cup",
                       "hover_over_cup", "cup_over_slot", "empty_at_slot")
    STAGE_NAMES = ("cup_picked_up", "cup_in_machine", "above_button")
    FINAL_STAGES = ("above_button", "pressed")

    # where the "default" setting puts the cup on the table (x, y ranges, m) at cup_spread 1
    CUP_RANGE = ((-0.14, 0.06), (-0.16, 0.0))

    def __init__(self, *args, final_stage: str = "above_button",
                 press_depth: float = 0.008, cup_spread: float = 1.0, **kwargs) -> None:
        _check_choice("final_stage", final_stage, self.FINAL_STAGES)
        if not 0.0 <= cup_spread <= 1.0:
            raise ValueError(f"cup_spread must be in [0, 1] (the fraction of CUP_RANGE the cup "
                             f"is placed over), got {cup_spread}")
        self.cup_spread = float(cup_spread)
        if not 0 < press_depth <= CoffeeMachine.BUTTON_TRAVEL:
            raise ValueError(f"press_depth must be in (0, {CoffeeMachine.BUTTON_TRAVEL}], got "
                             f"{press_depth}")
        self.final_stage = final_stage
        self.press_depth = float(press_depth)
        if final_stage == "pressed":
            self.STAGE_NAMES = ("cup_picked_up", "cup_in_machine", "button_pressed")
        super().__init__(*args, **kwargs)

    def _build_props(self) -> None:
        self.machine = CoffeeMachine()
        self._arena.attach(self.machine)

    def _place_props(self, physics, random_state) -> None:
        pos = MACHINE_POS + np.append(random_state.uniform(-0.02, 0.02, 2), 0.0)
        self.machine.set_pose(physics, position=pos)
        physics.bind(self.machine.button_joint).qpos = [0.0]
        physics.bind(self.machine.button_joint).qvel = [0.0]
        physics.forward()

    def _initial_state(self, physics, random_state) -> tuple[np.ndarray, bool]:
        slot = self.machine.slot_pos(physics)
        ee = self._random_ee(random_state)
        if self.setting in ("default", "arm_low", "gripper_around_cup", "grip_beside_cup",
                            "grip_over_cup", "hover_over_cup", "empty_at_slot"):
            xy = [0.5 * (lo + hi) + random_state.uniform(-0.5, 0.5) * self.cup_spread * (hi - lo)
                  for lo, hi in self.CUP_RANGE]
            self.cup.set_cup_pose(physics, [*xy, 0.0])
            if self.setting == "arm_low":
                ee = self._arm_low_start(np.asarray(xy), random_state)
            elif self.setting == "gripper_around_cup":
                ee = self._around_cup_start(np.asarray(xy), random_state)
            elif self.setting == "grip_beside_cup":
                ee = self._beside_cup_start(np.asarray(xy), random_state)
            elif self.setting in ("grip_over_cup", "hover_over_cup"):
                ee = self._over_cup_start(np.asarray(xy), random_state)
            elif self.setting == "empty_at_slot":
                # the open fingers where cup_over_slot holds the cup, and no cup in them:
                # what a planner on C_2 brings there after dropping the cup on the way
                ee = self._over_slot_start(slot, random_state)
        elif self.setting == "cup_in_gripper":
            ee = np.array([random_state.uniform(-0.1, 0.08), random_state.uniform(-0.12, 0.04),
                           random_state.uniform(0.1, 0.18)])
            return ee, True
        elif self.setting == "cup_over_slot":
            return self._over_slot_start(slot, random_state), True
        elif self.setting == "cup_in_machine":
            jitter = random_state.uniform(-0.008, 0.008, 2)
            self.cup.set_cup_pose(physics, [slot[0] + jitter[0], slot[1] + jitter[1], slot[2]])
        else:  # cup_near_machine
            self.cup.set_cup_pose(physics, [slot[0] - random_state.uniform(0.12, 0.17),
                                            slot[1] - random_state.uniform(0.06, 0.14), 0.0])
        return ee, False

    def _arm_low_start(self, cup_xy: np.ndarray, random_state) -> np.ndarray:
        """``arm_low``: the person leaves the open gripper low beside the cup (within
        ARM_LOW_XY of its axis, ARM_LOW_Z up), so random segments start where the fingers
        meet the cup, which random motion from the default heights rarely reaches. Over
        the cup itself the fingers start above its rim; the tcp stays over the cup's
        start range, which the camera frames."""
        (x_lo, x_hi), (y_lo, y_hi) = self.CUP_RANGE
        xy = np.clip(cup_xy + random_state.uniform(-ARM_LOW_XY, ARM_LOW_XY, 2),
                     [x_lo, y_lo], [x_hi, y_hi])
        z = random_state.uniform(*ARM_LOW_Z)
        opening = (self.embodiment.arm.finger_open if self.embodiment_name == "robot"
                   else FINGER_OPEN)
        if np.linalg.norm(xy - cup_xy) < CUP_RADIUS + opening:
            z = max(z, CUP_HEIGHT + PAD_BELOW_TCP + 0.01)
        return np.array([*xy, z])

    @staticmethod
    def _around_cup_start(cup_xy: np.ndarray, random_state) -> np.ndarray:
        """``gripper_around_cup``: the person puts the open fingers around the standing cup
        at its grasp height, so random segments hold the grasp itself (fingers closing on
        the cup, then lifting it), which random motion from anywhere else almost never
        records: the default settings' 261 random episodes hold no 0 -> 1 stage change."""
        xy = cup_xy + random_state.uniform(-AROUND_CUP_XY, AROUND_CUP_XY, 2)
        return np.array([*xy, CUP_GRASP_HEIGHT + random_state.uniform(*AROUND_CUP_Z)])

    @staticmethod
    def _beside_cup_start(cup_xy: np.ndarray, random_state) -> np.ndarray:
        """``grip_beside_cup``: the person leaves the closed fingers beside the standing cup
        (BESIDE_CUP_GAP from its side, about its grasp height), so random segments hold
        the near miss, closed on nothing next to the cup, which random motion records in
        17 of 8,091 frames (``docs/diagnose.md``) and a planner on C_1 finds first."""
        angle = random_state.uniform(0.0, 2.0 * np.pi)
        dist = CUP_RADIUS + random_state.uniform(*BESIDE_CUP_GAP)
        xy = cup_xy + dist * np.array([np.cos(angle), np.sin(angle)])
        return np.array([*xy, CUP_GRASP_HEIGHT + random_state.uniform(*BESIDE_CUP_Z)])

    @staticmethod
    def _over_cup_start(cup_xy: np.ndarray, random_state) -> np.ndarray:
        """``grip_over_cup``: the person leaves the closed fingers over the standing cup
        (within OVER_CUP_XY of its axis, the pads OVER_CUP_Z above its rim), so random
        segments hold the other near miss rung 2's planner stops on: closed on nothing a
        few centimetres above the cup, which from this camera differs from the cup held
        at that height by the cup's own few pixels (``docs/diagnose.md``).
        ``hover_over_cup`` starts the fingers open there instead: the hover that a planner
        on the open fingers around the cup (rung 2's ``at_cup`` waypoint) stops in, which
        from this camera looks like the fingers around it."""
        xy = cup_xy + random_state.uniform(-OVER_CUP_XY, OVER_CUP_XY, 2)
        return np.array([*xy, CUP_HEIGHT + PAD_BELOW_TCP + random_state.uniform(*OVER_CUP_Z)])

    @staticmethod
    def _over_slot_start(slot: np.ndarray, random_state) -> np.ndarray:
        """``cup_over_slot``: the person leaves the cup in the closed gripper just over the
        machine's slot (its axis within OVER_SLOT_XY of the slot's, its bottom OVER_SLOT_Z
        above the tray), so random segments hold stage 2's own moment: the cup let go
        into the slot, or beside it. Elsewhere no random frame has the cup held there,
        so a C_2 trained on them has never seen a held cup over the slot, nor a release
        beside it (``docs/diagnose.md``)."""
        xy = slot[:2] + random_state.uniform(-OVER_SLOT_XY, OVER_SLOT_XY, 2)
        bottom = slot[2] + random_state.uniform(*OVER_SLOT_Z)
        return np.array([*xy, bottom + CUP_GRASP_HEIGHT])

    def _fingers_closed_at_start(self) -> bool:
        return self.setting in ("grip_beside_cup", "grip_over_cup")

    def stage_predicates(self, physics) -> np.ndarray:
        cup = self.cup.bottom_pos(physics)
        slot = self.machine.slot_pos(physics)
        picked = self.embodiment.holding_cup(physics) and cup[2] >= self.lift_height
        in_slot = (np.linalg.norm(cup[:2] - slot[:2]) <= 0.025
                   and self._cup_upright_on(physics, slot[2]))
        if self.final_stage == "pressed":
            final = self.machine.button_depression(physics) >= self.press_depth
        else:
            final = self._above_button(physics)
        return np.array([picked, in_slot, final], dtype=bool)

    def _above_button(self, physics) -> bool:
        """The paper's last coffee stage: the gripper within 5 cm above the button."""
        ee, top = self.embodiment.ee_pos(physics), self.machine.button_top(physics)
        return bool(np.linalg.norm(ee[:2] - top[:2]) <= 0.04 and -0.02 <= ee[2] - top[2] <= 0.05)

    def privileged_spec(self) -> dict[str, tuple[int, ...]]:
        return {"ee_pos": (3,), "grip": (1,), "cup_pos": (3,), "cup_quat": (4,),
                "cup_upright": (1,), "cup_grasped": (1,), "slot_pos": (3,),
                "button_top": (3,), "button_pos": (1,)}

    def _state(self, physics) -> dict:
        state = self._cup_common(physics)
        state["slot_pos"] = self.machine.slot_pos(physics)
        state["button_top"] = self.machine.button_top(physics)
        state["button_pos"] = np.array([self.machine.button_depression(physics)])
        return state
