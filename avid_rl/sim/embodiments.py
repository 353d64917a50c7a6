"""The two embodiments behind one interface: the Sawyer gripper and the human hand.

Tasks talk only to this interface ("the end effector"), so stage predicates, settings and
scripted controllers are written once for both. The robot moves a mocap weld target and
grasps by contact; the human is posed kinematically and carries what it grasps.
"""

from __future__ import annotations

import numpy as np

from avid_rl.sim.human import GRIP_RATE, HumanArm
from avid_rl.sim.props import CUP_RADIUS, Cup, DrawerCabinet
from avid_rl.sim.sawyer import FINGER_OPEN, FINGER_WIDTH, Sawyer

GRASP_RADIUS = 0.045  # the human hand takes an object whose grasp point is this close
# the geoms that make up each embodiment's hand (what a framing check must see)
HAND_GEOMS = {"robot": ("sawyer/finger_left_pad", "sawyer/finger_right_pad"),
              "human": ("human/palm", "human/finger0_geom", "human/finger3_geom",
                        "human/thumb_geom")}


class Embodiment:
    """Common interface; ``workspace_low/high`` clip the end effector's target."""

    name = "base"

    def __init__(self, workspace_low: np.ndarray, workspace_high: np.ndarray,
                 max_speed: float) -> None:
        self.low = np.asarray(workspace_low, dtype=np.float64)
        self.high = np.asarray(workspace_high, dtype=np.float64)
        self.max_speed = float(max_speed)
        self.cup: Cup | None = None
        self.cabinet: DrawerCabinet | None = None
        self.machine = None
        self.skin_range = (0.0, 1.0)  # human skin tone range: 0 light .. 1 dark
        self._action = np.zeros(4)

    def set_props(self, cup: Cup, cabinet: DrawerCabinet | None, machine) -> None:
        self.cup, self.cabinet, self.machine = cup, cabinet, machine

    # interface -------------------------------------------------------------------
    def install(self, arena) -> None:
        raise NotImplementedError

    def initialize(self, physics, ee_start, random_state, holding_cup: bool = False,
                   fingers_closed: bool = False) -> None:
        """Place the end effector; ``holding_cup`` starts the cup in the closed grip,
        ``fingers_closed`` (without it) starts the grip closed on nothing."""
        raise NotImplementedError

    def before_step(self, physics, action: np.ndarray) -> None:
        self._action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)

    def before_substep(self, physics, dt: float, last: bool = True) -> None:
        """Advance one physics substep; ``last`` marks the substep before the frame."""
        raise NotImplementedError

    def ee_pos(self, physics) -> np.ndarray:
        raise NotImplementedError

    def command_pos(self, physics) -> np.ndarray:
        """Where the end effector is being driven to (robot: the mocap target)."""
        raise NotImplementedError

    def grip(self, physics) -> float:
        raise NotImplementedError

    def holding_cup(self, physics) -> bool:
        raise NotImplementedError

    def holding_handle(self, physics, between: bool = False) -> bool:
        raise NotImplementedError


class RobotEmbodiment(Embodiment):
    name = "robot"

    def __init__(self, *args, finger_open: float = FINGER_OPEN,
                 finger_width: float = FINGER_WIDTH, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.arm = Sawyer(finger_open=finger_open, finger_width=finger_width)
        self._pad_ids = None

    def install(self, arena) -> None:
        self.arm.install(arena)

    def _pads(self, physics) -> tuple[int, int]:
        if self._pad_ids is None or self._pad_ids[0] is not physics.model.ptr:
            ids = tuple(int(physics.model.name2id(f"sawyer/{n}_pad", "geom"))
                        for n in ("finger_left", "finger_right"))
            self._pad_ids = (physics.model.ptr, ids)
        return self._pad_ids[1]

    def initialize(self, physics, ee_start, random_state, holding_cup: bool = False,
                   fingers_closed: bool = False) -> None:
        ee_start = np.clip(ee_start, self.low, self.high)
        self.arm.place_tcp(physics, ee_start)
        self._action = np.zeros(4)
        if holding_cup:
            grasp = self.cup.grasp_site
            offset = np.array(grasp.pos, dtype=np.float64)
            self.cup.set_cup_pose(physics, ee_start - offset)
            self.arm.set_fingers(physics, CUP_RADIUS + 0.002)
            self.arm.set_grip(physics, True)
            self._action[3] = 1.0
        elif fingers_closed:
            self.arm.set_fingers(physics, 0.0)
            self.arm.set_grip(physics, True)
            self._action[3] = 1.0
        else:
            self.arm.set_fingers(physics, self.arm.finger_open)
            self.arm.set_grip(physics, False)

    def before_step(self, physics, action: np.ndarray) -> None:
        super().before_step(physics, action)
        self.arm.set_grip(physics, bool(self._action[3] > 0))

    def before_substep(self, physics, dt: float, last: bool = True) -> None:
        target = self.arm.target_pos(physics) + self._action[:3] * self.max_speed * dt
        self.arm.set_target(physics, np.clip(target, self.low, self.high))

    def ee_pos(self, physics) -> np.ndarray:
        return self.arm.tcp_pos(physics)

    def command_pos(self, physics) -> np.ndarray:
        return self.arm.target_pos(physics)

    def grip(self, physics) -> float:
        return self.arm.grip_closure(physics)

    def _pads_touch(self, physics, geom_id: int) -> bool:
        left, right = self._pads(physics)
        ncon = physics.data.ncon
        if ncon == 0:
            return False
        g1 = physics.data.contact.geom1[:ncon]
        g2 = physics.data.contact.geom2[:ncon]
        pairs = set(zip(g1.tolist(), g2.tolist(), strict=True))
        touch = [(geom_id, p) in pairs or (p, geom_id) in pairs for p in (left, right)]
        return all(touch)

    def holding_cup(self, physics) -> bool:
        if self._action[3] <= 0:
            return False
        return self._pads_touch(physics, int(physics.model.name2id("cup/cup_body", "geom")))

    def holding_handle(self, physics, between: bool = False) -> bool:
        """Both pads touch the handle bar and the grip closes; with ``between``, the bar's
        axis must also lie between the two pads along the closing direction (a grasp, not
        closed fingers pressed against the bar from one side: a hook)."""
        if self.cabinet is None or self._action[3] <= 0:
            return False
        gid = int(physics.model.name2id("drawer_cabinet/handle_bar", "geom"))
        if not self._pads_touch(physics, gid):
            return False
        return not between or self._bar_between_pads(physics, gid)

    def _bar_between_pads(self, physics, gid: int) -> bool:
        left, right = (physics.data.geom_xpos[i] for i in self._pads(physics))
        axis = left - right
        bar = physics.data.geom_xpos[gid]
        return float(np.dot(left - bar, axis)) > 0 > float(np.dot(right - bar, axis))


class HumanEmbodiment(Embodiment):
    name = "human"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.arm = HumanArm()
        self._ee = np.zeros(3)
        self._closure = 0.0
        self._attached: str | None = None
        self._offset = np.zeros(3)
        self._cup_quat = np.array([1.0, 0, 0, 0])
        self._drawer_ref = (0.0, 0.0)

    def install(self, arena) -> None:
        arena.attach(self.arm)

    def initialize(self, physics, ee_start, random_state, holding_cup: bool = False,
                   fingers_closed: bool = False) -> None:
        self.arm.randomize_look(physics, random_state, self.skin_range)
        self._ee = np.clip(np.asarray(ee_start, dtype=np.float64), self.low, self.high)
        self._action = np.zeros(4)
        self._attached = None
        self._closure = 0.0
        if holding_cup:
            offset = np.array(self.cup.grasp_site.pos, dtype=np.float64)
            self.cup.set_cup_pose(physics, self._ee - offset)
            self._closure = 1.0
            self._action[3] = 1.0
            self._attach_cup(physics)
        elif fingers_closed:
            self._closure = 1.0
            self._action[3] = 1.0
        self.arm.set_pose(physics, self._ee, self._closure)

    def _attach_cup(self, physics) -> None:
        self._attached = "cup"
        self._offset = self.cup.bottom_pos(physics) - self._ee
        self._cup_quat = self.cup.quat(physics)

    def before_substep(self, physics, dt: float, last: bool = True) -> None:
        self._ee = np.clip(self._ee + self._action[:3] * self.max_speed * dt, self.low,
                           self.high)
        target = 1.0 if self._action[3] > 0 else 0.0
        step = GRIP_RATE * dt
        self._closure = float(np.clip(target, self._closure - step, self._closure + step))
        if self._attached is None and self._closure >= 0.6 and target > 0:
            self._try_grasp(physics)
        elif self._attached is not None and self._closure < 0.4:
            self._attached = None
        if last:  # the arm collides with nothing: only the pose the camera sees matters
            self.arm.set_pose(physics, self._ee, self._closure)
        self.carry(physics)

    def _try_grasp(self, physics) -> None:
        ee = self._ee
        cup_grasp = np.array(physics.bind(self.cup.grasp_site).xpos)
        if np.linalg.norm(cup_grasp - ee) <= GRASP_RADIUS:
            self._attach_cup(physics)
            return
        if self.cabinet is not None:
            if np.linalg.norm(self.cabinet.handle_pos(physics) - ee) <= GRASP_RADIUS:
                self._attached = "drawer"
                self._drawer_ref = (self.cabinet.drawer_open(physics), float(ee[1]))

    def carry(self, physics) -> None:
        """Move what the hand holds with it (called every substep)."""
        if self._attached == "cup":
            self.cup.set_cup_pose(physics, self._ee + self._offset, self._cup_quat)
        elif self._attached == "drawer":
            q0, y0 = self._drawer_ref
            self.cabinet.set_drawer_open(physics, q0 - (self._ee[1] - y0))
        if self.machine is not None:
            # fingertips push the button when the hand comes down on it
            top = self.machine.button_top(physics)
            if np.linalg.norm(self._ee[:2] - top[:2]) < 0.035:
                depth = float(np.clip(top[2] - (self._ee[2] - 0.01), 0.0,
                                      self.machine.BUTTON_TRAVEL))
                if depth > 0:
                    jnt = physics.bind(self.machine.button_joint)
                    jnt.qpos = [-depth]
                    jnt.qvel = [0.0]

    def ee_pos(self, physics) -> np.ndarray:
        return self.arm.ee_pos(physics)

    def command_pos(self, physics) -> np.ndarray:
        return self._ee.copy()

    def grip(self, physics) -> float:
        return float(self._closure)

    def holding_cup(self, physics) -> bool:
        return self._attached == "cup"

    def holding_handle(self, physics, between: bool = False) -> bool:
        # the kinematic hand attaches the drawer only from its grasp: always between
        return self._attached == "drawer"

    @property
    def attached(self) -> str | None:
        return self._attached
