"""``cup_retrieval`` (5 stages): grasp the drawer handle, open the drawer, lift clear, pick
the cup, put it on top of the cabinet."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from avid_rl.sim.props import CUP_RADIUS, DrawerCabinet
from avid_rl.sim.tasks.base import CABINET_POS, AvidTask


def _rgba(value: Sequence[float]) -> tuple[float, ...]:
    """``task.sim.handle_rgba``: 3 or 4 numbers in [0, 1] (alpha 1 when left out)."""
    try:
        rgba = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        rgba = ()
    if len(rgba) not in (3, 4) or not all(0.0 <= v <= 1.0 for v in rgba):
        raise ValueError(f"handle_rgba must be 3 or 4 numbers in [0, 1] (r, g, b[, a]), "
                         f"got {value!r}")
    return rgba if len(rgba) == 4 else (*rgba, 1.0)


class CupRetrievalTask(AvidTask):
    """Grasp the drawer handle, open the drawer, lift clear, pick the cup, put it on top."""

    NAME = "cup_retrieval"
    SETTINGS = ("default", "drawer_open", "cup_in_gripper", "cup_on_cabinet",
                "drawer_open_cup_on_table")
    STAGE_NAMES = ("handle_grasped", "drawer_open", "gripper_lifted", "cup_picked_up",
                   "cup_on_cabinet")
    LIFT_CLEARANCE = 0.07  # stage 3: end effector this far above the cabinet top

    HANDLE_GRASPS = ("contact", "between")

    def __init__(self, *args, drawer_open_distance: float = 0.12,
                 handle_grasp: str = "contact", handle_rgba: Sequence[float] | None = None,
                 **kwargs) -> None:
        if not 0 < drawer_open_distance < DrawerCabinet.MAX_OPEN:
            raise ValueError(f"drawer_open_distance must be in (0, {DrawerCabinet.MAX_OPEN}), "
                             f"got {drawer_open_distance}")
        if handle_grasp not in self.HANDLE_GRASPS:
            raise ValueError(f"handle_grasp must be one of {self.HANDLE_GRASPS}, "
                             f"got {handle_grasp!r}")
        self.drawer_open_distance = float(drawer_open_distance)
        # stage 1's predicate: both pads on the bar ("contact", a hook counts), or also the
        # bar between the pads ("between", the demos' grasp)
        self.handle_between = handle_grasp == "between"
        # the bar's colour (None: metal, as every figure before the option was measured):
        # a probe of how well a 64x64 frame shows the bar between the pads
        self.handle_rgba = DrawerCabinet.METAL if handle_rgba is None else _rgba(handle_rgba)
        super().__init__(*args, **kwargs)

    def _build_props(self) -> None:
        self.cabinet = DrawerCabinet(handle_rgba=self.handle_rgba)
        self._arena.attach(self.cabinet)

    def _place_props(self, physics, random_state) -> None:
        pos = CABINET_POS + np.append(random_state.uniform(-0.02, 0.02, 2), 0.0)
        self.cabinet.set_pose(physics, position=pos)
        self.cabinet.set_drawer_open(physics, 0.0)
        physics.forward()

    def _cup_in_drawer(self, physics, random_state) -> None:
        inside = self.cabinet.inside_pos(physics)
        jitter = random_state.uniform(-0.012, 0.012, 2)
        self.cup.set_cup_pose(physics, [inside[0] + jitter[0], inside[1] + jitter[1],
                                        inside[2]])

    def _initial_state(self, physics, random_state) -> tuple[np.ndarray, bool]:
        ee = self._random_ee(random_state)
        setting = self.setting
        if setting in ("drawer_open", "cup_in_gripper", "drawer_open_cup_on_table"):
            self.cabinet.set_drawer_open(physics, random_state.uniform(0.15, 0.18))
            physics.forward()
        top = self.cabinet.top_pos(physics)
        if setting in ("default", "drawer_open"):
            self._cup_in_drawer(physics, random_state)
        elif setting == "cup_in_gripper":
            ee = np.array([random_state.uniform(-0.05, 0.1), random_state.uniform(-0.14, 0.0),
                           random_state.uniform(0.14, 0.22)])
            return ee, True
        elif setting == "cup_on_cabinet":
            jitter = random_state.uniform(-0.03, 0.03, 2)
            self.cup.set_cup_pose(physics, [top[0] + jitter[0], top[1] + jitter[1], top[2]])
        else:  # drawer_open_cup_on_table
            self.cup.set_cup_pose(physics, [random_state.uniform(0.0, 0.12),
                                            random_state.uniform(-0.16, -0.04), 0.0])
        return ee, False

    def stage_predicates(self, physics) -> np.ndarray:
        ee = self.embodiment.ee_pos(physics)
        cup = self.cup.bottom_pos(physics)
        handle = self.cabinet.handle_pos(physics)
        top = self.cabinet.top_pos(physics)
        holding_handle = self.embodiment.holding_handle(physics, self.handle_between)
        grasped = holding_handle
        opened = self.cabinet.drawer_open(physics) >= self.drawer_open_distance
        # "moving the arm up and out of the way" (the paper's §V) of a drawer still open:
        # an arm that pushes the drawer shut on its way up has failed the stage
        lifted = (opened and not holding_handle and self.embodiment.grip(physics) < 0.5
                  and ee[2] >= top[2] + self.LIFT_CLEARANCE
                  and np.linalg.norm(ee[:2] - handle[:2]) > 0.05)
        floor = self.cabinet.inside_pos(physics)[2]
        picked = self.embodiment.holding_cup(physics) and cup[2] >= floor + self.lift_height
        rel = cup[:2] - top[:2]
        on_top = (abs(rel[0]) <= DrawerCabinet.HALF_X - CUP_RADIUS * 0.5
                  and abs(rel[1]) <= DrawerCabinet.HALF_Y - CUP_RADIUS * 0.5
                  and self._cup_upright_on(physics, top[2]))
        return np.array([grasped, opened, lifted, picked, on_top], dtype=bool)

    def privileged_spec(self) -> dict[str, tuple[int, ...]]:
        return {"ee_pos": (3,), "grip": (1,), "cup_pos": (3,), "cup_quat": (4,),
                "cup_upright": (1,), "cup_grasped": (1,), "drawer_pos": (1,),
                "handle_pos": (3,), "handle_grasped": (1,), "cabinet_top": (3,)}

    def _state(self, physics) -> dict:
        state = self._cup_common(physics)
        state["drawer_pos"] = np.array([self.cabinet.drawer_open(physics)])
        state["handle_pos"] = self.cabinet.handle_pos(physics)
        state["handle_grasped"] = np.array([float(self.embodiment.holding_handle(
            physics, self.handle_between))])
        state["cabinet_top"] = self.cabinet.top_pos(physics)
        return state
