"""What every AVID task shares: arena, one embodiment, the camera, the action, stages, settling.

The tasks themselves live one per module (:mod:`avid_rl.sim.tasks.coffee`,
:mod:`avid_rl.sim.tasks.cup_retrieval`), as in dm_control's manipulation suite.
"""

from __future__ import annotations

import numpy as np
from dm_control import composer
from dm_control.composer.observation import observable
from dm_env import specs

from avid_rl.sim.arena import (
    CAMERA_FRAMINGS,
    TABLE_CENTRE_Y,
    TABLE_HALF,
    CameraRenderer,
    LabArena,
    aimed,
    pitched,
    zoomed,
)
from avid_rl.sim.embodiments import Embodiment, HumanEmbodiment, RobotEmbodiment
from avid_rl.sim.props import CoffeeMachine, Cup, DrawerCabinet
from avid_rl.sim.sawyer import FINGER_OPEN, FINGER_WIDTH

DEFAULT_WORKSPACE_LOW = (-0.38, -0.28, 0.025)
DEFAULT_WORKSPACE_HIGH = (0.38, 0.32, 0.42)
MACHINE_POS = np.array([0.2, 0.12, 0.0])
CABINET_POS = np.array([-0.2, 0.14, 0.0])
UPRIGHT_COS = float(np.cos(np.deg2rad(15.0)))  # "upright": axis within 15 deg of vertical
TOPPLED_COS = 0.5  # beyond 60 deg the cup has fallen over: unrecoverable
LIFT_HEIGHT = 0.04  # "picked up": cup bottom this far above where it rests
EMBODIMENTS = ("robot", "human")


def _check_choice(kind: str, value: str, valid) -> None:
    if value not in valid:
        raise ValueError(f"unknown {kind} {value!r}; valid {kind}s: {', '.join(valid)}")


def _number(name: str, value):
    """``value`` as a float, or a ValueError that names the setting (an override such as
    ``+task.sim.finger_width=abc`` would otherwise fail inside numpy, unnamed)."""
    if value is None:
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None


class AvidTask(composer.Task):
    """Shared machinery: arena, embodiment, camera, action, stages, settling."""

    NAME = "base"
    SETTINGS: tuple[str, ...] = ()
    # settings random data cycles through only when data.robot_random.settings names them
    OPT_IN_SETTINGS: tuple[str, ...] = ()
    STAGE_NAMES: tuple[str, ...] = ()

    def __init__(self, embodiment: str = "robot", setting: str = "default",
                 image_size: int = 64, control_timestep: float = 0.05,
                 physics_timestep: float = 0.005, shadows: bool = False,
                 workspace_low=DEFAULT_WORKSPACE_LOW, workspace_high=DEFAULT_WORKSPACE_HIGH,
                 max_speed: float = 0.6, skin_range=(0.0, 1.0),
                 camera_pitch: float | None = None, camera_fovy: float | None = None,
                 camera_target=None, lift_height: float = LIFT_HEIGHT,
                 finger_open: float = FINGER_OPEN, finger_width: float = FINGER_WIDTH,
                 table_friction: float | None = None) -> None:
        _check_choice("embodiment", embodiment, EMBODIMENTS)
        lift_height, finger_open, finger_width, table_friction = (
            _number(name, value) for name, value in (
                ("lift_height", lift_height), ("finger_open", finger_open),
                ("finger_width", finger_width), ("table_friction", table_friction)))
        if table_friction is not None and not (np.isfinite(table_friction)
                                               and 0.05 <= table_friction <= 2.0):
            raise ValueError(f"table_friction must be in [0.05, 2] (the sliding friction of "
                             f"everything on the table; unset, the cup's 1.2), got "
                             f"{table_friction!r}")
        if not (np.isfinite(lift_height) and 0.0 < lift_height <= 0.2):
            raise ValueError(f"lift_height must be in (0, 0.2] m (how far above where it rests "
                             f"the held cup's bottom must be for \"picked up\"), got "
                             f"{lift_height!r}")
        self.lift_height = float(lift_height)
        skin_range = tuple(float(v) for v in skin_range)
        if len(skin_range) != 2 or not 0.0 <= skin_range[0] <= skin_range[1] <= 1.0:
            raise ValueError(f"skin_range must be (lo, hi) with 0 <= lo <= hi <= 1 (0 light, "
                             f"1 dark), got {skin_range!r}")
        _check_choice(f"setting for task {self.NAME!r}", setting, self.SETTINGS)
        if not isinstance(image_size, (int, np.integer)) or image_size <= 0:
            raise ValueError(f"image_size must be a positive int, got {image_size!r}")
        low = np.asarray(workspace_low, dtype=np.float64)
        high = np.asarray(workspace_high, dtype=np.float64)
        if low.shape != (3,) or high.shape != (3,):
            raise ValueError(f"workspace_low/high must be 3 numbers, got {workspace_low!r} and "
                             f"{workspace_high!r}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError(f"workspace bounds must be finite, got low={low}, high={high}")
        if not np.all(low < high):
            raise ValueError(f"workspace_low must be < workspace_high on every axis, got "
                             f"low={low.tolist()}, high={high.tolist()}")
        if not (np.isfinite(max_speed) and max_speed > 0):
            raise ValueError(f"max_speed must be a positive number, got {max_speed!r}")
        if physics_timestep <= 0 or control_timestep <= 0:
            raise ValueError("control_timestep and physics_timestep must be positive, got "
                             f"{control_timestep} and {physics_timestep}")
        ratio = control_timestep / physics_timestep
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(f"control_timestep ({control_timestep}) must be a multiple of "
                             f"physics_timestep ({physics_timestep})")
        self.embodiment_name = embodiment
        self.setting = setting
        self.image_size = int(image_size)
        self.workspace_low, self.workspace_high = low, high
        self.stage = 0
        framing = CAMERA_FRAMINGS[self.NAME]
        if camera_pitch is not None:  # a probe of the view angle; the framings are the lab's
            framing = pitched(framing, camera_pitch)
        if camera_target is not None:  # probes of the goal's size in pixels, likewise
            framing = aimed(framing, camera_target)
        if camera_fovy is not None:
            framing = zoomed(framing, camera_fovy)
        self._arena = LabArena(shadows=shadows, framing=framing, table_friction=table_friction)
        self._arena.mjcf_model.option.timestep = physics_timestep
        cls = RobotEmbodiment if embodiment == "robot" else HumanEmbodiment
        # the robot's open fingers (m from the centre line) and its pads' width across the
        # grip: probes of the gripper's clearance around the cup; the human hand has none
        grip = ({"finger_open": float(finger_open), "finger_width": float(finger_width)}
                if embodiment == "robot" else {})
        self.embodiment: Embodiment = cls(low, high, max_speed, **grip)
        self.embodiment.skin_range = skin_range
        self.embodiment.install(self._arena)
        self.cup = Cup()
        self._arena.add_free_entity(self.cup)
        self.machine: CoffeeMachine | None = None
        self.cabinet: DrawerCabinet | None = None
        self._build_props()
        self.embodiment.set_props(self.cup, self.cabinet, self.machine)
        self._arena.mjcf_model.visual.quality.offsamples = 0  # MSAA doubles CPU frame time
        self.camera = CameraRenderer(self._arena.camera, self.image_size)
        pixels = observable.Generic(lambda physics: self.camera.render(physics))
        pixels.enabled = True
        self._task_observables = {"pixels": pixels}
        self.set_timesteps(control_timestep=control_timestep,
                           physics_timestep=physics_timestep)

    # --- composer hooks ----------------------------------------------------------
    @property
    def root_entity(self) -> LabArena:
        return self._arena

    @property
    def task_observables(self) -> dict:
        return self._task_observables

    @property
    def num_stages(self) -> int:
        return len(self.STAGE_NAMES)

    def action_spec(self, physics) -> specs.BoundedArray:
        return specs.BoundedArray((4,), np.float32, -np.ones(4, np.float32),
                                  np.ones(4, np.float32), name="action")

    def initialize_episode(self, physics, random_state) -> None:
        self.stage = 0
        self._place_props(physics, random_state)
        ee, holding = self._initial_state(physics, random_state)
        on_nothing = self._fingers_closed_at_start()
        self.embodiment.initialize(physics, ee, random_state, holding_cup=holding,
                                   fingers_closed=on_nothing)
        closed = holding or on_nothing
        physics.forward()
        # let the cup settle and the fingers close before the first frame
        self.embodiment.before_step(physics, np.array([0, 0, 0, 1.0 if closed else -1.0]))
        for i in range(20):
            self.embodiment.before_substep(physics, 0.0, last=i == 19)
            physics.step()

    def before_step(self, physics, action, random_state) -> None:
        self._substep = 0
        self.embodiment.before_step(physics, action)

    def before_substep(self, physics, action, random_state) -> None:
        self._substep += 1
        last = self._substep >= self.physics_steps_per_control_step
        self.embodiment.before_substep(physics, self.physics_timestep, last=last)

    def after_step(self, physics, random_state) -> None:
        preds = self.stage_predicates(physics)
        while self.stage < self.num_stages and preds[self.stage]:
            self.stage += 1

    def get_reward(self, physics) -> float:
        return 0.0

    # --- shared state ------------------------------------------------------------
    def _cup_common(self, physics) -> dict:
        return {
            "ee_pos": self.embodiment.ee_pos(physics),
            "grip": np.array([self.embodiment.grip(physics)]),
            "cup_pos": self.cup.bottom_pos(physics),
            "cup_quat": self.cup.quat(physics),
            "cup_upright": np.array([self.cup.axis_up(physics)]),
            "cup_grasped": np.array([float(self.embodiment.holding_cup(physics))]),
        }

    def privileged_spec(self) -> dict[str, tuple[int, ...]]:
        """Keys and shapes of ``privileged_state`` (fixed per task)."""
        raise NotImplementedError

    def privileged_state(self, physics) -> dict[str, np.ndarray]:
        state = self._state(physics)
        return {key: np.asarray(state[key], dtype=np.float32).reshape(shape)
                for key, shape in self.privileged_spec().items()}

    def _state(self, physics) -> dict:
        raise NotImplementedError

    def unrecoverable(self, physics) -> bool:
        """Cup toppled, off the table, or out of the end effector's reach."""
        pos = self.cup.bottom_pos(physics)
        if self.cup.axis_up(physics) < TOPPLED_COS and not self.embodiment.holding_cup(physics):
            return True
        hx, hy = TABLE_HALF
        off_table = (abs(pos[0]) > hx or abs(pos[1] - TABLE_CENTRE_Y) > hy or pos[2] < -0.03)
        margin = 0.05
        out_of_reach = bool(np.any(pos[:2] < self.workspace_low[:2] - margin)
                            or np.any(pos[:2] > self.workspace_high[:2] + margin))
        return bool(off_table or out_of_reach)

    def stage_predicates(self, physics) -> np.ndarray:
        raise NotImplementedError

    def _build_props(self) -> None:
        raise NotImplementedError

    def _place_props(self, physics, random_state) -> None:
        raise NotImplementedError

    def _initial_state(self, physics, random_state) -> tuple[np.ndarray, bool]:
        raise NotImplementedError

    def _fingers_closed_at_start(self) -> bool:
        """Whether a setting starts the fingers closed on nothing (holding starts them on
        the cup)."""
        return False

    @staticmethod
    def _random_ee(random_state) -> np.ndarray:
        return np.array([random_state.uniform(-0.08, 0.08), random_state.uniform(-0.08, 0.04),
                         random_state.uniform(0.2, 0.28)])

    def _cup_upright_on(self, physics, surface_z: float) -> bool:
        pos = self.cup.bottom_pos(physics)
        return bool(self.cup.axis_up(physics) >= UPRIGHT_COS
                    and surface_z - 0.006 <= pos[2] <= surface_z + 0.015)
