"""Waypoint controllers that complete every stage of every task, for both embodiments.

A demo is a list of waypoints (end-effector target, grip, arrival tolerance, dwell). Each
target is computed from the *current* privileged state when the waypoint becomes active
(so the cup is picked up from wherever the opened drawer carried it) and jittered once per
episode; a small Gaussian noise is added to every action. The action is a proportional
step towards the target, clipped to [-1, 1]: the end effector moves at ``max_speed`` until
it is within one step of the target. The robot is steered on its mocap target (the weld
lags the command slightly) but must *arrive* with its real tool centre point; the human
hand is kinematic, so both are the same. Controllers are privileged (they read physics);
they exist to record demonstrations with known stage boundaries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avid_rl.sim.props import CUP_GRASP_HEIGHT
from avid_rl.sim.tasks import TASK_NAMES, _check_choice

CARRY_Z = 0.15  # tool centre point height when carrying the cup to the machine
OPEN, CLOSE = -1.0, 1.0


@dataclass
class Waypoint:
    """``target(ctrl)`` -> xyz, evaluated when the waypoint becomes active."""

    target: object
    grip: float
    tol: float = 0.015
    dwell: int = 0
    jitter: float = 1.0  # multiplier of the per-episode jitter scale
    max_steps: int = 25
    label: str = ""


class ScriptedController:
    """Waypoint policy for ``task`` and ``embodiment``; ``reset(env)`` then ``act(ts)``."""

    def __init__(self, task: str, embodiment: str = "robot",
                 rng: np.random.RandomState | int | None = None, noise: float = 0.1,
                 jitter: float = 0.01) -> None:
        _check_choice("task", task, TASK_NAMES)
        _check_choice("embodiment", embodiment, ("robot", "human"))
        if not (np.isfinite(noise) and noise >= 0):
            raise ValueError(f"noise must be >= 0, got {noise!r}")
        self.task_name = task
        self.embodiment = embodiment
        self.rng = rng if isinstance(rng, np.random.RandomState) else np.random.RandomState(rng)
        self.noise = float(noise)
        self.jitter = float(jitter)
        self._env = None
        self._plan: list[Waypoint] = []

    # --- plans ------------------------------------------------------------------
    def _coffee_plan(self, task) -> list[Waypoint]:
        final = task.final_stage

        def cup_xy(c):
            return c.state["cup_pos"][:2]

        def slot(c):
            return c.state["slot_pos"]

        def button(c):
            return c.state["button_top"]

        press = final == "pressed"
        button_grip = CLOSE if press else OPEN
        button_dz = 0.008 if press else 0.03
        return [
            Waypoint(lambda c: [*cup_xy(c), c.state["cup_pos"][2] + CUP_GRASP_HEIGHT + 0.07],
                     OPEN, tol=0.02, label="above cup"),
            Waypoint(lambda c: [*cup_xy(c), c.state["cup_pos"][2] + CUP_GRASP_HEIGHT], OPEN,
                     tol=0.008, jitter=0.3, label="at cup"),
            Waypoint(None, CLOSE, dwell=3, label="grasp"),
            Waypoint(lambda c: [*c.ee()[:2], CARRY_Z], CLOSE, tol=0.03, jitter=0.0,
                     label="lift"),
            Waypoint(lambda c: [*slot(c)[:2], CARRY_Z], CLOSE, tol=0.012, jitter=0.3,
                     label="over slot"),
            Waypoint(lambda c: [*slot(c)[:2], slot(c)[2] + CUP_GRASP_HEIGHT + 0.004], CLOSE,
                     tol=0.008, jitter=0.0, label="in slot"),
            Waypoint(None, OPEN, dwell=2, label="release"),
            Waypoint(lambda c: [slot(c)[0], slot(c)[1] - 0.1, slot(c)[2] + 0.07], OPEN,
                     tol=0.02, jitter=0.3, label="out of slot"),
            Waypoint(lambda c: [button(c)[0] - 0.02, slot(c)[1] - 0.1, button(c)[2] + 0.07],
                     button_grip, tol=0.025, label="up"),
            Waypoint(lambda c: [*button(c)[:2], button(c)[2] + 0.06], button_grip, tol=0.012,
                     jitter=0.3, label="over button"),
            Waypoint(lambda c: [*button(c)[:2], button(c)[2] + button_dz], button_grip,
                     tol=0.008, jitter=0.2, dwell=2, label="at button"),
        ]

    def _reach_plan(self, task) -> list[Waypoint]:
        def cup(c):
            return c.state["cup_pos"]

        def button(c):
            return c.state["button_top"]

        return [
            Waypoint(lambda c: [*cup(c)[:2], cup(c)[2] + CUP_GRASP_HEIGHT + 0.07], OPEN,
                     tol=0.02, label="above cup"),
            Waypoint(lambda c: [*cup(c)[:2], cup(c)[2] + CUP_GRASP_HEIGHT], OPEN, tol=0.008,
                     jitter=0.3, dwell=2, label="at cup"),
            Waypoint(lambda c: [*c.ee()[:2], CARRY_Z], OPEN, tol=0.03, jitter=0.0, label="up"),
            Waypoint(lambda c: [*button(c)[:2], button(c)[2] + 0.06], OPEN, tol=0.012,
                     jitter=0.3, label="over button"),
            Waypoint(lambda c: [*button(c)[:2], button(c)[2] + 0.03], OPEN, tol=0.008,
                     jitter=0.2, dwell=2, label="at button"),
        ]

    def _cup_retrieval_plan(self, task) -> list[Waypoint]:
        pull = 0.17

        def handle(c):
            return c.state["handle_pos"]

        def top(c):
            return c.state["cabinet_top"]

        def cup(c):
            return c.state["cup_pos"]

        hold = {}

        def remember_handle(c):
            hold["h"] = handle(c).copy()
            return hold["h"]

        return [
            Waypoint(lambda c: [*handle(c)[:2], handle(c)[2] + 0.07], OPEN, tol=0.02,
                     label="above handle"),
            Waypoint(lambda c: remember_handle(c), OPEN, tol=0.008, jitter=0.2,
                     label="at handle"),
            Waypoint(None, CLOSE, dwell=3, label="grasp handle"),
            Waypoint(lambda c: [hold["h"][0], hold["h"][1] - pull, hold["h"][2]], CLOSE,
                     tol=0.012, jitter=0.2, label="pull"),
            Waypoint(None, OPEN, dwell=2, label="release handle"),
            Waypoint(lambda c: [*c.ee()[:2], top(c)[2] + 0.1], OPEN, tol=0.03, jitter=0.0,
                     label="lift"),
            Waypoint(lambda c: [*cup(c)[:2], top(c)[2] + 0.1], OPEN, tol=0.015, jitter=0.3,
                     label="above cup"),
            Waypoint(lambda c: [*cup(c)[:2], cup(c)[2] + CUP_GRASP_HEIGHT], OPEN, tol=0.008,
                     jitter=0.2, label="at cup"),
            Waypoint(None, CLOSE, dwell=3, label="grasp cup"),
            Waypoint(lambda c: [*c.ee()[:2], top(c)[2] + CUP_GRASP_HEIGHT + 0.05], CLOSE,
                     tol=0.02, jitter=0.0, label="lift cup"),
            Waypoint(lambda c: [*top(c)[:2], top(c)[2] + CUP_GRASP_HEIGHT + 0.05], CLOSE,
                     tol=0.015, jitter=0.5, label="over cabinet"),
            Waypoint(lambda c: [*c.ee()[:2], top(c)[2] + CUP_GRASP_HEIGHT + 0.005], CLOSE,
                     tol=0.008, jitter=0.0, label="place"),
            Waypoint(None, OPEN, dwell=2, label="release cup"),
            Waypoint(lambda c: [*c.ee()[:2], top(c)[2] + 0.16], OPEN, tol=0.03, jitter=0.0,
                     label="retreat"),
        ]

    # --- running ----------------------------------------------------------------
    def reset(self, env) -> None:
        """Bind to ``env`` (after ``env.reset()``) and draw this episode's jitter."""
        task = env.task
        if task.NAME != self.task_name:
            raise ValueError(f"controller is for task {self.task_name!r}, env runs "
                             f"{task.NAME!r}")
        if task.embodiment_name != self.embodiment:
            raise ValueError(f"controller is for the {self.embodiment} embodiment, env has "
                             f"{task.embodiment_name!r}")
        self._env = env
        self._plan = {"coffee": self._coffee_plan, "cup_retrieval": self._cup_retrieval_plan,
                      "reach": self._reach_plan}[self.task_name](task)
        self._offsets = [self.rng.uniform(-1, 1, 3) * self.jitter * wp.jitter
                         for wp in self._plan]
        self._speed = self.rng.uniform(0.85, 1.0)
        self._index = 0
        self._steps_here = 0
        self._target = None
        self._dwell_left = 0
        self._active = False
        self._grip = OPEN
        self.state = task.privileged_state(env.physics)

    def set_offset(self, label: str, offset) -> None:
        """Move waypoint ``label``'s target by ``offset`` (m, xyz) this episode, in place of
        its drawn jitter (after ``reset``): a grasp beside the handle for a probe of what the
        camera shows (benchmarks/bench_handle_ceiling.py)."""
        labels = [wp.label for wp in self._plan]
        if label not in labels:
            raise ValueError(f"no waypoint {label!r} in this plan (it has: {labels})")
        offset = np.asarray(offset, dtype=np.float64)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"offset must be 3 finite numbers (m), got {offset.tolist()!r}")
        self._offsets[labels.index(label)] = offset

    def start_at(self, label: str) -> None:
        """Skip the plan's waypoints before ``label`` this episode (after ``reset``): a plan
        from the middle of the task, e.g. the carry to the slot from a cup already in the
        gripper (benchmarks/bench_stage_plans.py)."""
        labels = [wp.label for wp in self._plan]
        if label not in labels:
            raise ValueError(f"no waypoint {label!r} in this plan (it has: {labels})")
        self._index = labels.index(label)
        self._active = False

    def ee(self) -> np.ndarray:
        return np.asarray(self.state["ee_pos"], dtype=np.float64)

    @property
    def done(self) -> bool:
        """True once every waypoint has been visited."""
        return self._index >= len(self._plan)

    @property
    def waypoint(self) -> str:
        return self._plan[self._index].label if not self.done else "done"

    def _activate(self) -> None:
        wp = self._plan[self._index]
        self._steps_here = 0
        self._dwell_left = wp.dwell
        if wp.target is None:
            self._target = None
        else:
            self._target = np.asarray(wp.target(self), dtype=np.float64) + \
                self._offsets[self._index]

    def act(self, timestep=None) -> np.ndarray:
        """Next action (dx, dy, dz, grip) in [-1, 1], float32."""
        if self._env is None:
            raise RuntimeError("call reset(env) before act()")
        env = self._env
        task = env.task
        physics = env.physics
        self.state = task.privileged_state(physics)
        emb = task.embodiment
        while not self.done:
            if not self._active:
                self._activate()
                self._active = True
            wp = self._plan[self._index]
            if (self._arrived(wp) and self._dwell_left <= 0) or self._steps_here >= wp.max_steps:
                self._index += 1
                self._active = False
                continue
            break
        action = np.zeros(4)
        if self.done:
            action[3] = self._grip
            return action.astype(np.float32)
        wp = self._plan[self._index]
        self._grip = wp.grip
        action[3] = wp.grip
        if self._target is not None:
            scale = emb.max_speed * task.control_timestep
            delta = self._target - emb.command_pos(physics)
            if np.linalg.norm(delta) < scale:
                # near the goal, aim past the weld's lag so the tool arrives, not hovers
                delta += 0.5 * (self._target - self.ee())
            else:
                delta = delta + self.rng.normal(0, self.noise, 3) * scale
            action[:3] = np.clip(delta / scale, -self._speed, self._speed)
        if self._arrived(wp):
            self._dwell_left -= 1
        self._steps_here += 1
        return np.clip(action, -1, 1).astype(np.float32)

    def _arrived(self, wp: Waypoint) -> bool:
        return self._target is None or np.linalg.norm(self.ee() - self._target) <= wp.tol


def run_demo(env, controller: ScriptedController, max_steps: int = 120):
    """Roll out one scripted episode; returns (timesteps, actions, stages per step)."""
    ts = env.reset()
    controller.reset(env)
    steps, actions, stages = [ts], [], [env.task.stage]
    for _ in range(max_steps):
        action = controller.act(ts)
        ts = env.step(action)
        steps.append(ts)
        actions.append(action)
        stages.append(env.task.stage)
        if env.task.stage >= env.task.num_stages and controller.done:
            break
    return steps, np.array(actions), np.array(stages)


__all__ = ["ScriptedController", "Waypoint", "run_demo"]
