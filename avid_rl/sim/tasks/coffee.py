"""``coffee`` (3 stages): pick up the cup, put it upright in the machine's slot, go to (or
press) the button."""

from __future__ import annotations

import numpy as np

from avid_rl.sim.props import CoffeeMachine
from avid_rl.sim.tasks.base import LIFT_HEIGHT, MACHINE_POS, AvidTask, _check_choice


class CoffeeTask(AvidTask):
    """Pick up the cup, put it upright in the machine's slot, go to (or press) the button."""

    NAME = "coffee"
    SETTINGS = ("default", "cup_in_gripper", "cup_in_machine", "cup_near_machine")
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
        if self.setting == "default":
            xy = [0.5 * (lo + hi) + random_state.uniform(-0.5, 0.5) * self.cup_spread * (hi - lo)
                  for lo, hi in self.CUP_RANGE]
            self.cup.set_cup_pose(physics, [*xy, 0.0])
        elif self.setting == "cup_in_gripper":
            ee = np.array([random_state.uniform(-0.1, 0.08), random_state.uniform(-0.12, 0.04),
                           random_state.uniform(0.1, 0.18)])
            return ee, True
        elif self.setting == "cup_in_machine":
            jitter = random_state.uniform(-0.008, 0.008, 2)
            self.cup.set_cup_pose(physics, [slot[0] + jitter[0], slot[1] + jitter[1], slot[2]])
        else:  # cup_near_machine
            self.cup.set_cup_pose(physics, [slot[0] - random_state.uniform(0.12, 0.17),
                                            slot[1] - random_state.uniform(0.06, 0.14), 0.0])
        return ee, False

    def stage_predicates(self, physics) -> np.ndarray:
        cup = self.cup.bottom_pos(physics)
        slot = self.machine.slot_pos(physics)
        picked = self.embodiment.holding_cup(physics) and cup[2] >= LIFT_HEIGHT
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
