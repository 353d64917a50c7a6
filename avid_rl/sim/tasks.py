"""Composer tasks ``coffee`` (3 stages) and ``cup_retrieval`` (5 stages).

Each task builds the arena, one embodiment (robot *or* human; never both in view) and its
props, exposes a 64x64 ``pixels`` camera observable rendered once per control step, takes
the 4-D action (dx, dy, dz, grip) in [-1, 1], and answers three questions about physics
state that oracles and evaluation use: ``stage_predicates`` (strict success predicate of
every stage, holding *now*), ``privileged_state`` (fixed keys and shapes per task) and
``unrecoverable`` (cup toppled / off the table / out of reach). Initial states are drawn
per episode within ranges, from a named setting (the paper's human interventions).
"""

from __future__ import annotations

import mujoco
import numpy as np
from dm_control import composer
from dm_control.composer.observation import observable
from dm_env import specs

from avid_rl.sim.arena import CAMERA_FRAMINGS, TABLE_CENTRE_Y, TABLE_HALF, LabArena
from avid_rl.sim.embodiments import Embodiment, HumanEmbodiment, RobotEmbodiment
from avid_rl.sim.props import CUP_RADIUS, CoffeeMachine, Cup, DrawerCabinet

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


class CameraRenderer:
    """Renders the fixed camera with one persistent ``mujoco.Renderer`` per physics.

    dm_control's ``MJCFCamera`` builds a camera object and goes through a render thread
    on every call; a kept renderer is about twice as fast on CPU (llvmpipe), which is most
    of the per-step budget.
    """

    def __init__(self, camera, image_size: int) -> None:
        self._camera = camera
        self.image_size = image_size
        self._renderer = None
        self._model_ptr = None
        self._camera_id = -1

    def render(self, physics) -> np.ndarray:
        if self._renderer is None or self._model_ptr is not physics.model.ptr:
            self.close()
            self._renderer = mujoco.Renderer(physics.model.ptr, self.image_size,
                                             self.image_size)
            self._model_ptr = physics.model.ptr
            self._camera_id = int(physics.bind(self._camera).element_id)
        self._renderer.update_scene(physics.data.ptr, camera=self._camera_id)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: the GL context may already be gone
            pass


class AvidTask(composer.Task):
    """Shared machinery: arena, embodiment, camera, action, stages, settling."""

    NAME = "base"
    SETTINGS: tuple[str, ...] = ()
    STAGE_NAMES: tuple[str, ...] = ()

    def __init__(self, embodiment: str = "robot", setting: str = "default",
                 image_size: int = 64, control_timestep: float = 0.05,
                 physics_timestep: float = 0.005, shadows: bool = False,
                 workspace_low=DEFAULT_WORKSPACE_LOW, workspace_high=DEFAULT_WORKSPACE_HIGH,
                 max_speed: float = 0.6, skin_range=(0.0, 1.0)) -> None:
        _check_choice("embodiment", embodiment, EMBODIMENTS)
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
        self._arena = LabArena(shadows=shadows, framing=CAMERA_FRAMINGS[self.NAME])
        self._arena.mjcf_model.option.timestep = physics_timestep
        cls = RobotEmbodiment if embodiment == "robot" else HumanEmbodiment
        self.embodiment: Embodiment = cls(low, high, max_speed)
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
        self.embodiment.initialize(physics, ee, random_state, holding_cup=holding)
        physics.forward()
        # let the cup settle and the fingers close before the first frame
        self.embodiment.before_step(physics, np.array([0, 0, 0, 1.0 if holding else -1.0]))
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

    @staticmethod
    def _random_ee(random_state) -> np.ndarray:
        return np.array([random_state.uniform(-0.08, 0.08), random_state.uniform(-0.08, 0.04),
                         random_state.uniform(0.2, 0.28)])

    def _cup_upright_on(self, physics, surface_z: float) -> bool:
        pos = self.cup.bottom_pos(physics)
        return bool(self.cup.axis_up(physics) >= UPRIGHT_COS
                    and surface_z - 0.006 <= pos[2] <= surface_z + 0.015)


class CoffeeTask(AvidTask):
    """Pick up the cup, put it upright in the machine's slot, go to (or press) the button."""

    NAME = "coffee"
    SETTINGS = ("default", "cup_in_gripper", "cup_in_machine", "cup_near_machine")
    STAGE_NAMES = ("cup_picked_up", "cup_in_machine", "above_button")
    FINAL_STAGES = ("above_button", "pressed")

    def __init__(self, *args, final_stage: str = "above_button",
                 press_depth: float = 0.008, **kwargs) -> None:
        _check_choice("final_stage", final_stage, self.FINAL_STAGES)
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
            self.cup.set_cup_pose(physics, [random_state.uniform(-0.14, 0.06),
                                            random_state.uniform(-0.16, 0.0), 0.0])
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
        ee = self.embodiment.ee_pos(physics)
        slot = self.machine.slot_pos(physics)
        picked = self.embodiment.holding_cup(physics) and cup[2] >= LIFT_HEIGHT
        in_slot = (np.linalg.norm(cup[:2] - slot[:2]) <= 0.025
                   and self._cup_upright_on(physics, slot[2]))
        if self.final_stage == "pressed":
            final = self.machine.button_depression(physics) >= self.press_depth
        else:
            top = self.machine.button_top(physics)
            final = (np.linalg.norm(ee[:2] - top[:2]) <= 0.04
                     and -0.02 <= ee[2] - top[2] <= 0.05)
        return np.array([picked, in_slot, final], dtype=bool)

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


class CupRetrievalTask(AvidTask):
    """Grasp the drawer handle, open the drawer, lift clear, pick the cup, put it on top."""

    NAME = "cup_retrieval"
    SETTINGS = ("default", "drawer_open", "cup_in_gripper", "cup_on_cabinet",
                "drawer_open_cup_on_table")
    STAGE_NAMES = ("handle_grasped", "drawer_open", "gripper_lifted", "cup_picked_up",
                   "cup_on_cabinet")
    LIFT_CLEARANCE = 0.07  # stage 3: end effector this far above the cabinet top

    def __init__(self, *args, drawer_open_distance: float = 0.12, **kwargs) -> None:
        if not 0 < drawer_open_distance < DrawerCabinet.MAX_OPEN:
            raise ValueError(f"drawer_open_distance must be in (0, {DrawerCabinet.MAX_OPEN}), "
                             f"got {drawer_open_distance}")
        self.drawer_open_distance = float(drawer_open_distance)
        super().__init__(*args, **kwargs)

    def _build_props(self) -> None:
        self.cabinet = DrawerCabinet()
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
        holding_handle = self.embodiment.holding_handle(physics)
        grasped = holding_handle
        opened = self.cabinet.drawer_open(physics) >= self.drawer_open_distance
        lifted = (not holding_handle and self.embodiment.grip(physics) < 0.5
                  and ee[2] >= top[2] + self.LIFT_CLEARANCE
                  and np.linalg.norm(ee[:2] - handle[:2]) > 0.05)
        floor = self.cabinet.inside_pos(physics)[2]
        picked = self.embodiment.holding_cup(physics) and cup[2] >= floor + LIFT_HEIGHT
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
        state["handle_grasped"] = np.array([float(self.embodiment.holding_handle(physics))])
        state["cabinet_top"] = self.cabinet.top_pos(physics)
        return state


TASKS = {"coffee": CoffeeTask, "cup_retrieval": CupRetrievalTask}
TASK_NAMES = tuple(TASKS)


def settings_for(task: str) -> list[str]:
    """Named initial-state settings of ``task`` (``default`` first)."""
    _check_choice("task", task, TASK_NAMES)
    return list(TASKS[task].SETTINGS)


def make_task(task: str, **kwargs) -> AvidTask:
    _check_choice("task", task, TASK_NAMES)
    return TASKS[task](**kwargs)


def make_composer_env(task: str = "coffee", embodiment: str = "robot",
                      setting: str = "default", image_size: int = 64,
                      control_timestep: float = 0.05, shadows: bool = False,
                      workspace_low=DEFAULT_WORKSPACE_LOW, workspace_high=DEFAULT_WORKSPACE_HIGH,
                      time_limit: float = float("inf"), random_state=None,
                      physics_timestep: float = 0.005, max_speed: float = 0.6,
                      **task_kwargs) -> composer.Environment:
    """Build the composer environment for ``task`` with one embodiment (see docs/sim.md)."""
    if not (time_limit > 0):
        raise ValueError(f"time_limit must be > 0, got {time_limit}")
    task_obj = make_task(task, embodiment=embodiment, setting=setting, image_size=image_size,
                         control_timestep=control_timestep, physics_timestep=physics_timestep,
                         shadows=shadows, workspace_low=workspace_low,
                         workspace_high=workspace_high, max_speed=max_speed, **task_kwargs)
    return composer.Environment(task_obj, time_limit=time_limit, random_state=random_state,
                                strip_singleton_obs_buffer_dim=True,
                                raise_exception_on_physics_error=False,
                                # every per-episode change is written into physics
                                # (poses, colours), so one compile serves all episodes
                                recompile_mjcf_every_episode=False)
