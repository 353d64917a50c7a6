"""Rung 1 of the diagnostic ladder: CEM planning in the true simulator, privileged reward.

If the stage machine cannot solve a task even when its planner plans in the *real*
physics with a hand-shaped reward and its "classifier" is the task's own predicate, the
fault lies in the ladder's control loop or the task, not in AVID's learned parts. This
module supplies those privileged parts:

* :class:`SimCEM` runs MPC-CEM over copies of the live MuJoCo state with
  ``mujoco.rollout`` (no pixels, no learned model, no step of the real env).
* :func:`shaped_reward` scores simulator quantities for a goal stage.
* :func:`predicate_prob` is the task's stage predicate as a 0/1 "probability".

Everything here reads the simulator's state: it is a diagnostic only and never enters
AVID's reward or its learned components.

Fidelity: dm_control's legacy stepping finishes a substep with ``mj_step2`` on the
position stage computed at the end of the previous substep, so the mocap target written in
``before_substep`` acts one substep later. The rollout reproduces that by feeding substep
``k`` the mocap target of substep ``k - 1`` (the live one for ``k = 0``); with the live
``qacc_warmstart`` the predicted states then match the real env bit for bit.
"""

from __future__ import annotations

import os
from typing import Any

import mujoco
import numpy as np
import torch
from mujoco import rollout as mj_rollout

from avid_rl.envs.avid_env import AvidEnv
from avid_rl.planners.base import check_cem_sizes, trial_seed
from avid_rl.sim.props import CUP_HEIGHT, CUP_RADIUS, DrawerCabinet
from avid_rl.sim.sawyer import DOWN_QUAT, FINGER_CLOSED_TARGET, PAD_BELOW_TCP
from avid_rl.sim.tasks import LIFT_HEIGHT, UPRIGHT_COS, CupRetrievalTask
from avid_rl.sim.tasks.reach import fingers_at_cup

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CONTROL = (mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS
            | mujoco.mjtState.mjSTATE_MOCAP_QUAT)
HOME_Z = 0.24  # stage 0 target height of the tcp: the middle of the reset range
NUM_STAGES = {"coffee": 3, "cup_retrieval": 5, "reach": 2}
_GRASP_RANGE = 0.08  # contacts are only checked with the tcp this close to the object

# site / joint / geom names (composer prefixes each entity's model name)
_SITES = {"tcp": "sawyer/tcp", "cup_bottom": "cup/cup_bottom", "cup_grasp": "cup/cup_grasp"}
_TASK_SITES = {
    "coffee": {"slot": "coffee_machine/slot", "button_top": "coffee_machine/button_top"},
    "cup_retrieval": {"handle": "drawer_cabinet/handle", "inside": "drawer_cabinet/inside",
                      "top": "drawer_cabinet/top_centre"},
}
_TASK_SITES["reach"] = _TASK_SITES["coffee"]  # reach is the coffee scene
_TASK_JOINTS = {"coffee": "coffee_machine/button_slide", "reach": "coffee_machine/button_slide",
                "cup_retrieval": "drawer_cabinet/drawer_slide"}
_FINGERS = ("sawyer/finger_left_slide", "sawyer/finger_right_slide")
_PADS = ("sawyer/finger_left_pad", "sawyer/finger_right_pad")


def _task_params(env: AvidEnv) -> dict[str, Any]:
    task = env.composer_env.task
    return {"final_stage": getattr(task, "final_stage", "above_button"),
            "press_depth": float(getattr(task, "press_depth", 0.008)),
            "drawer_open_distance": float(getattr(task, "drawer_open_distance", 0.12)),
            "lift_height": float(getattr(task, "lift_height", LIFT_HEIGHT))}


class _SceneReader:
    """Turns full-physics state rows into the quantities the predicates use.

    Positions come from ``mj_kinematics`` on one scratch MjData per row; contacts (for
    "holding") from ``mj_collision``, only where the grip is commanded closed and the tcp
    is near the object, since only then can both pads touch it.
    """

    def __init__(self, env: AvidEnv) -> None:
        if env.embodiment != "robot":
            raise ValueError(f"SimCEM plans for the robot embodiment, got {env.embodiment!r}")
        self.task_name = env.task_name
        if self.task_name not in NUM_STAGES:
            raise ValueError(f"unknown task {self.task_name!r}")
        self.model = env.physics.model.ptr
        m = self.model
        self.scratch = mujoco.MjData(m)
        names = {**_SITES, **_TASK_SITES[self.task_name]}
        self.site_keys = list(names)
        self.site_ids = np.array([m.site(n).id for n in names.values()])
        self.bottom_row = self.site_keys.index("cup_bottom")
        self.bottom_id = int(m.site(_SITES["cup_bottom"]).id)
        self.qpos_off = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        self.nq = m.nq
        self.finger_adr = np.array([m.jnt_qposadr[m.joint(n).id] for n in _FINGERS])
        self.finger_open = float(env.composer_env.task.embodiment.arm.finger_open)
        self.task_adr = int(m.jnt_qposadr[m.joint(_TASK_JOINTS[self.task_name]).id])
        self.pads = tuple(int(m.geom(n).id) for n in _PADS)
        self.cup_geom = int(m.geom("cup/cup_body").id)
        self.handle_geom = (int(m.geom("drawer_cabinet/handle_bar").id)
                            if self.task_name == "cup_retrieval" else -1)

    def _holding(self, geom: int) -> bool:
        d = self.scratch
        n = d.ncon
        if n == 0:
            return False
        g = d.contact.geom[:n]
        touch = [bool(np.any(((g[:, 0] == geom) & (g[:, 1] == p))
                             | ((g[:, 0] == p) & (g[:, 1] == geom)))) for p in self.pads]
        return all(touch)

    def read(self, states: np.ndarray, grip_cmd: np.ndarray) -> dict[str, np.ndarray]:
        """``states [M, nstate]`` (mjSTATE_FULLPHYSICS), ``grip_cmd [M]`` -> quantities [M]."""
        m, d = self.model, self.scratch
        qpos = states[:, self.qpos_off:self.qpos_off + self.nq]
        rows = len(states)
        xpos = np.empty((rows, len(self.site_ids), 3))
        axis_z = np.empty(rows)
        held_cup = np.zeros(rows, dtype=bool)
        held_handle = np.zeros(rows, dtype=bool)
        q_view, site_xpos, site_xmat = d.qpos, d.site_xpos, d.site_xmat
        ids, tcp, grasp = self.site_ids, 0, self.site_keys.index("cup_grasp")
        handle = self.site_keys.index("handle") if self.handle_geom >= 0 else -1
        for i in range(rows):
            q_view[:] = qpos[i]
            mujoco.mj_kinematics(m, d)
            xpos[i] = site_xpos[ids]
            axis_z[i] = site_xmat[self.bottom_id, 8]
            if not grip_cmd[i]:
                continue
            near_cup = np.linalg.norm(xpos[i, tcp] - xpos[i, grasp]) < _GRASP_RANGE
            near_handle = handle >= 0 and (np.linalg.norm(xpos[i, tcp] - xpos[i, handle])
                                           < _GRASP_RANGE)
            if near_cup or near_handle:
                mujoco.mj_collision(m, d)
                held_cup[i] = near_cup and self._holding(self.cup_geom)
                held_handle[i] = bool(near_handle) and self._holding(self.handle_geom)
        site = {k: xpos[:, j] for j, k in enumerate(self.site_keys)}
        opening = qpos[:, self.finger_adr].mean(-1)
        out = {
            "ee_pos": site["tcp"],
            "grip": np.clip(1.0 - opening / self.finger_open, 0.0, 1.0),
            "grip_cmd": np.asarray(grip_cmd, dtype=np.float64),
            "cup_pos": site["cup_bottom"],
            "cup_grasp": site["cup_grasp"],
            "cup_up": axis_z,
            "cup_held": held_cup.astype(np.float64),
        }
        if self.task_name in ("coffee", "reach"):
            depth = -qpos[:, self.task_adr]
            top = site["button_top"].copy()
            top[:, 2] -= depth  # exactly as CoffeeMachine.button_top computes it
            out.update(slot_pos=site["slot"], button_top=top, button_depth=depth)
        else:
            out.update(drawer_pos=qpos[:, self.task_adr].copy(), handle_pos=site["handle"],
                       handle_held=held_handle.astype(np.float64), cabinet_top=site["top"],
                       drawer_floor=site["inside"][:, 2].copy())
        return out


# Predicates (0-based) that a task's own initial states may satisfy, so "back at the start
# of stage 1" ignores them: cup_retrieval's reset pose is above the cabinet top and away
# from the handle, so "gripper_lifted" holds at the resets of its drawer-open settings.
RESET_IGNORES = {"coffee": (), "cup_retrieval": (2,), "reach": ()}


def at_reset(task_name: str, preds: np.ndarray) -> np.ndarray:
    """Stage 0 "predicate": no stage predicate holds, but for those in ``RESET_IGNORES``."""
    keep = [i for i in range(preds.shape[-1]) if i not in RESET_IGNORES[task_name]]
    return ~preds[..., keep].any(-1)


def _finger_actuators(model: mujoco.MjModel) -> list[int]:
    return [int(model.actuator(f"{n}_act").id) for n in _FINGERS]


def _live_state(env: AvidEnv) -> tuple[np.ndarray, bool]:
    """The live full-physics state row and whether the grip is commanded closed."""
    m, d = env.physics.model.ptr, env.physics.data.ptr
    state = np.empty(mujoco.mj_stateSize(m, _FULL))
    mujoco.mj_getState(m, d, state, _FULL)
    opened = float(env.composer_env.task.embodiment.arm.finger_open)
    closed = bool(d.ctrl[_finger_actuators(m)[0]] < 0.5 * (FINGER_CLOSED_TARGET + opened))
    return state, closed


def sim_quantities(env: AvidEnv) -> dict[str, np.ndarray]:
    """Quantities of the live physics (shapes ``[1, ...]``), the way the planner sees them."""
    state, closed = _live_state(env)
    return _SceneReader(env).read(state[None], np.array([closed]))


# --------------------------------------------------------------------------- predicates
def quantity_predicates(task_name: str, q: dict[str, np.ndarray], *,
                        final_stage: str = "above_button", press_depth: float = 0.008,
                        drawer_open_distance: float = 0.12,
                        lift_height: float = LIFT_HEIGHT) -> np.ndarray:
    """The tasks' stage predicates recomputed from quantities: ``bool [..., num_stages]``.

    Mirrors ``stage_predicates`` of :mod:`avid_rl.sim.tasks` so rewards can pay a bonus
    for reaching the goal stage on predicted states.
    """
    ee, cup, up = q["ee_pos"], q["cup_pos"], q["cup_up"]
    held = q["cup_held"] > 0

    def upright_on(z: np.ndarray) -> np.ndarray:
        return (up >= UPRIGHT_COS) & (cup[..., 2] >= z - 0.006) & (cup[..., 2] <= z + 0.015)

    if task_name == "reach":
        return np.stack([fingers_at_cup(ee, cup, up), _above_button(ee, q["button_top"])],
                        axis=-1)
    if task_name == "coffee":
        slot, top = q["slot_pos"], q["button_top"]
        picked = held & (cup[..., 2] >= lift_height)
        in_slot = (np.linalg.norm(cup[..., :2] - slot[..., :2], axis=-1) <= 0.025) & upright_on(
            slot[..., 2])
        if final_stage == "pressed":
            final = q["button_depth"] >= press_depth
        else:
            final = _above_button(ee, top)
        return np.stack([picked, in_slot, final], axis=-1)
    if task_name == "cup_retrieval":
        handle, top = q["handle_pos"], q["cabinet_top"]
        grasped = q["handle_held"] > 0
        opened = q["drawer_pos"] >= drawer_open_distance
        lifted = (opened & ~grasped & (q["grip"] < 0.5)
                  & (ee[..., 2] >= top[..., 2] + CupRetrievalTask.LIFT_CLEARANCE)
                  & (np.linalg.norm(ee[..., :2] - handle[..., :2], axis=-1) > 0.05))
        picked = held & (cup[..., 2] >= q["drawer_floor"] + lift_height)
        rel = np.abs(cup[..., :2] - top[..., :2])
        on_top = ((rel[..., 0] <= DrawerCabinet.HALF_X - CUP_RADIUS * 0.5)
                  & (rel[..., 1] <= DrawerCabinet.HALF_Y - CUP_RADIUS * 0.5)
                  & upright_on(top[..., 2]))
        return np.stack([grasped, opened, lifted, picked, on_top], axis=-1)
    raise ValueError(f"unknown task {task_name!r}; valid tasks: {', '.join(NUM_STAGES)}")


def _above_button(ee: np.ndarray, top: np.ndarray) -> np.ndarray:
    rel_z = ee[..., 2] - top[..., 2]
    return (_xy(ee, top) <= 0.04) & (rel_z >= -0.02) & (rel_z <= 0.05)


# ------------------------------------------------------------------------ shaped reward
def _xy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a[..., :2] - b[..., :2], axis=-1)


def _reach(ee: np.ndarray, target: np.ndarray, clear_z: np.ndarray) -> np.ndarray:
    """Distance to ``target`` that also asks to stay above ``clear_z`` until over it.

    Coming down beside the object would knock it with the finger pads; the grasp needs a
    vertical approach (fingers close along x with ~2 cm slack on each side).
    """
    xy = _xy(ee, target)
    low = np.maximum(0.0, clear_z - ee[..., 2]) * (xy > 0.02)
    return xy + np.abs(ee[..., 2] - target[..., 2]) + 2.0 * low


def _pick(q: dict[str, np.ndarray], floor_z: np.ndarray,
          lift_height: float = LIFT_HEIGHT) -> np.ndarray:
    """Reach the cup's grasp point with the gripper open, close on it, lift it."""
    ee, cup, held = q["ee_pos"], q["cup_pos"], q["cup_held"]
    grasp = q["cup_grasp"]
    reach = _reach(ee, grasp, cup[..., 2] + CUP_HEIGHT + PAD_BELOW_TCP + 0.01)
    far = reach > 0.03
    shortfall = np.maximum(0.0, floor_z + lift_height + 0.01 - cup[..., 2])
    return (-reach - 0.2 * q["grip_cmd"] * far + 0.5 * held - 5.0 * held * shortfall
            - 0.5 * (1.0 - q["cup_up"]))


def _place(q: dict[str, np.ndarray], target: np.ndarray, carry_z: np.ndarray,
           radius: float) -> np.ndarray:
    """Carry the held cup above ``target`` at ``carry_z``, lower it there, then let go."""
    cup, held, up = q["cup_pos"], q["cup_held"], q["cup_up"]
    xy = _xy(cup, target)
    over = xy <= radius
    z_goal = np.where(over, target[..., 2], carry_z)
    lifted = cup[..., 2] >= carry_z - 0.02
    down = over & (cup[..., 2] - target[..., 2] < 0.015)
    keep = np.where(down, 1.0 - q["grip_cmd"], held)  # hold while carrying, release there
    return (-2.0 * xy * np.where(lifted | over, 1.0, 0.25) - 2.0 * np.abs(cup[..., 2] - z_goal)
            - 0.5 * (1.0 - up) + 0.3 * keep)


def _above_button_shaping(q: dict[str, np.ndarray]) -> np.ndarray:
    """Go 1.5 cm above the button's top, staying above it until over it, gripper open."""
    ee, top = q["ee_pos"], q["button_top"]
    target = top.copy()
    target[..., 2] += 0.015
    clear = 2.0 * np.maximum(0.0, top[..., 2] + 0.04 - ee[..., 2]) * (_xy(ee, top) > 0.04)
    return -np.linalg.norm(ee - target, axis=-1) - clear - 0.2 * q["grip_cmd"]


def shaped_reward(task_name: str, quantities: dict[str, np.ndarray], stage: int, *,
                  final_stage: str = "above_button", press_depth: float = 0.008,
                  drawer_open_distance: float = 0.12,
                  lift_height: float = LIFT_HEIGHT) -> np.ndarray:
    """Privileged shaped reward ``[...]`` for reaching goal ``stage`` (1-based; 0: reset).

    Diagnostic only: it reads the simulator's state (see :func:`sim_quantities`) and never
    enters AVID's reward. Each stage's term is a distance-style shaping towards what that
    stage's predicate checks, plus +1 where the predicate itself holds; stage 0 is the
    initial-state target (tcp back at ``HOME_Z``, gripper open, cup resting upright, drawer
    closed, +1 where :func:`at_reset` holds) used to reset to the start of stage 1.
    Distances are in metres.
    """
    num = NUM_STAGES.get(task_name)
    if num is None:
        raise ValueError(f"unknown task {task_name!r}; valid tasks: {', '.join(NUM_STAGES)}")
    if not 0 <= stage <= num:
        raise ValueError(f"stage must be in [0, {num}] for {task_name}, got {stage}")
    q = quantities
    preds = quantity_predicates(task_name, q, final_stage=final_stage,
                                press_depth=press_depth,
                                drawer_open_distance=drawer_open_distance,
                                lift_height=lift_height)
    ee, cup, up, grip_cmd = q["ee_pos"], q["cup_pos"], q["cup_up"], q["grip_cmd"]
    if stage == 0:
        r = (-np.abs(ee[..., 2] - HOME_Z) * (1.0 - q["cup_held"]) - 0.3 * grip_cmd
             - 2.0 * np.maximum(cup[..., 2], 0.0) - 0.5 * (1.0 - up)
             + at_reset(task_name, preds))
        if task_name == "cup_retrieval":
            r = r - 2.0 * q["drawer_pos"] - 0.5 * q["handle_held"]
        return r
    bonus = preds[..., stage - 1].astype(np.float64)
    if task_name == "reach":
        if stage == 1:  # _pick's approach, without the grasp and the lift
            reach = _reach(ee, q["cup_grasp"], cup[..., 2] + CUP_HEIGHT + PAD_BELOW_TCP + 0.01)
            return -reach - 0.2 * grip_cmd - 0.5 * (1.0 - up) + bonus
        return _above_button_shaping(q) + bonus
    if task_name == "coffee":
        if stage == 1:
            return _pick(q, np.zeros_like(cup[..., 2]), lift_height) + bonus
        slot = q["slot_pos"]
        if stage == 2:
            return _place(q, slot, slot[..., 2] + 0.03, 0.02) + bonus
        top = q["button_top"]
        in_slot = preds[..., 1]
        if final_stage == "pressed":
            clear = 2.0 * np.maximum(0.0, top[..., 2] + 0.04 - ee[..., 2]) * (_xy(ee, top) > 0.04)
            # closed fingertips push the cap down by press_depth
            target = top.copy()
            target[..., 2] += PAD_BELOW_TCP - press_depth - 0.004
            r = (-_xy(ee, top) - np.abs(ee[..., 2] - target[..., 2]) - clear + 0.2 * grip_cmd
                 + 5.0 * q["button_depth"])
        else:
            r = _above_button_shaping(q)
        return r + 0.5 * in_slot - 0.5 * q["cup_held"] + bonus
    handle, top = q["handle_pos"], q["cabinet_top"]
    grasped = q["handle_held"]
    open_short = np.maximum(0.0, drawer_open_distance + 0.01 - q["drawer_pos"])
    if stage == 1:
        reach = _reach(ee, handle, handle[..., 2] + 0.026 + PAD_BELOW_TCP + 0.01)
        return -reach - 0.2 * grip_cmd * (reach > 0.03) + 0.5 * grasped + bonus
    if stage == 2:
        return (-np.linalg.norm(ee - handle, axis=-1) - 3.0 * open_short + 0.5 * grasped
                + bonus)
    if stage == 3:
        lift_z = top[..., 2] + CupRetrievalTask.LIFT_CLEARANCE + 0.01
        away = np.maximum(0.0, 0.06 - _xy(ee, handle))
        return (-0.5 * grip_cmd - 0.5 * grasped - 2.0 * np.maximum(0.0, lift_z - ee[..., 2])
                - 2.0 * away - 2.0 * open_short + bonus)
    if stage == 4:
        return _pick(q, q["drawer_floor"], lift_height) - open_short + bonus
    radius = min(DrawerCabinet.HALF_X, DrawerCabinet.HALF_Y) - 2 * CUP_RADIUS
    return _place(q, top, top[..., 2] + 0.03, radius) + bonus


def predicate_prob(env: AvidEnv, stage: int) -> float:
    """1.0 if stage ``stage``'s predicate holds on the live physics now, else 0.0.

    Stage 0 means "no stage predicate holds" (but for ``RESET_IGNORES``: cup_retrieval's
    reset pose over an open drawer satisfies "gripper_lifted"). The privileged stand-in for
    the learned stage classifier that the ladder's stage machine thresholds.
    """
    task = env.composer_env.task
    if not 0 <= stage <= task.num_stages:
        raise ValueError(f"stage must be in [0, {task.num_stages}], got {stage}")
    preds = np.asarray(task.stage_predicates(env.physics), dtype=bool)
    if stage == 0:
        return float(at_reset(env.task_name, preds))
    return float(preds[stage - 1])


# ----------------------------------------------------------------------------- planner
class SimCEM:
    """MPC with the cross-entropy method in the true simulator (``mujoco.rollout``).

    Same CEM as :class:`~avid_rl.planners.cem.LatentCEM` (diagonal Gaussian refit to the
    elites, warm start, ``keep_mean`` incumbent) but each candidate is rolled out from a
    copy of the env's live physics state, with the mocap target driven exactly as
    :class:`~avid_rl.sim.embodiments.RobotEmbodiment` drives it, and scored with
    :func:`shaped_reward`. The live physics is never written.

    Args:
        horizon: planned decision steps H; each is held for ``action_repeat`` env steps.
        num_candidates, num_elites, iterations: CEM sizes.
        init_std, min_std: sampling std at the start of a plan, and its floor.
        warm_start: start from the previous plan shifted by one decision step.
        reward_on: ``"all"`` sums the reward of every predicted env step, ``"last"``
            scores only the final state.
        action_repeat: replan every ``action_repeat`` calls, repeating the action between.
        keep_mean: candidate 0 is the current mean.
        seed: seeds the sampling generator.
        threads: rollout threads; default the CPUs this process may run on.
    """

    def __init__(self, horizon: int = 8, num_candidates: int = 300, num_elites: int = 30,
                 iterations: int = 3, init_std: float = 1.0, min_std: float = 0.05,
                 warm_start: bool = True, reward_on: str = "all", action_repeat: int = 1,
                 keep_mean: bool = True, seed: int | None = None,
                 threads: int | None = None) -> None:
        check_cem_sizes(horizon, num_candidates, num_elites, iterations, action_repeat,
                        reward_on)
        if min_std < 0 or init_std <= 0:
            raise ValueError(f"need init_std > 0 and min_std >= 0, got {init_std}, {min_std}")
        self.horizon, self.num_candidates = int(horizon), int(num_candidates)
        self.num_elites, self.iterations = int(num_elites), int(iterations)
        self.init_std, self.min_std = float(init_std), float(min_std)
        self.warm_start, self.reward_on, self.keep_mean = bool(warm_start), reward_on, keep_mean
        self.action_repeat = int(action_repeat)
        self.threads = len(os.sched_getaffinity(0)) if threads is None else int(threads)
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads}")
        self.seed = None if seed is None else int(seed)
        self.rng = np.random.default_rng(seed)
        self._pool: mj_rollout.Rollout | None = None
        self._datas: list[mujoco.MjData] = []
        self._reader: _SceneReader | None = None
        self._bufs: dict[str, np.ndarray] = {}
        self._prev_plan: np.ndarray | None = None
        self._cached_action: np.ndarray | None = None
        self._calls = 0
        self.last_plan: np.ndarray | None = None
        self.last_score: float | None = None

    # ------------------------------------------------------------------------- state
    def reset(self) -> None:
        """Forget the warm start and the held action (new episode or new goal stage)."""
        self._prev_plan = None
        self._cached_action = None
        self._calls = 0

    def reseed(self, seed: int) -> None:
        """Restart the sampling generator for one evaluation trial (see
        :func:`avid_rl.planners.base.trial_seed`)."""
        self.rng = np.random.default_rng(trial_seed(self.seed, seed))

    def close(self) -> None:
        """Stop the rollout thread pool."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass

    def _setup(self, env: AvidEnv) -> _SceneReader:
        """Thread pool, per-thread MjData and scene reader, rebuilt only for a new model."""
        model = env.physics.model.ptr
        if self._reader is None or self._reader.model is not model:
            self._reader = _SceneReader(env)
            self._datas = [mujoco.MjData(model) for _ in range(self.threads)]
            self._bufs = {}
        if self._pool is None:
            self._pool = mj_rollout.Rollout(nthread=self.threads if self.threads > 1 else 0)
        return self._reader

    def _buf(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        b = self._bufs.get(name)
        if b is None or b.shape != shape:
            b = np.empty(shape)
            self._bufs[name] = b
        return b

    # ------------------------------------------------------------------------ rollout
    def _controls(self, env: AvidEnv, steps: np.ndarray) -> np.ndarray:
        """Per-substep (ctrl, mocap pos, mocap quat) rows ``[N, L * substeps, 9]``."""
        task = env.composer_env.task
        emb = task.embodiment
        m, d = env.physics.model.ptr, env.physics.data.ptr
        n, L, _ = steps.shape
        sub = int(task.physics_steps_per_control_step)
        dt = task.physics_timestep
        a = np.clip(steps, -1.0, 1.0)
        ctrl = self._buf("controls", (n, L * sub, mujoco.mj_stateSize(m, _CONTROL)))
        ctrl[:, :, :m.nu] = d.ctrl
        fingers = np.repeat(np.where(a[:, :, 3] > 0, FINGER_CLOSED_TARGET, emb.arm.finger_open),
                            sub, axis=1)
        for act in _finger_actuators(m):
            ctrl[:, :, act] = fingers
        mocap = ctrl[:, :, m.nu:m.nu + 3]
        ctrl[:, :, m.nu + 3:] = DOWN_QUAT
        mocap[:, 0] = d.mocap_pos[0]  # substep 0 still sees the live target (see module doc)
        ctrl[:, 0, m.nu + 3:] = d.mocap_quat[0]
        pos = np.repeat(d.mocap_pos[:1], n, axis=0)
        delta = a[:, :, :3] * emb.max_speed * dt  # same operation order as the embodiment
        for k in range(L * sub - 1):
            pos = np.clip(pos + delta[:, k // sub], emb.low, emb.high)
            mocap[:, k + 1] = pos
        return ctrl

    def _rollout(self, env: AvidEnv, steps: np.ndarray) -> np.ndarray:
        """Full-physics states after every substep ``[N, L * substeps, nstate]``."""
        m, d = env.physics.model.ptr, env.physics.data.ptr
        n = len(steps)
        state0 = np.empty(mujoco.mj_stateSize(m, _FULL))
        mujoco.mj_getState(m, d, state0, _FULL)
        ctrl = self._controls(env, steps)
        out = self._buf("states", (n, ctrl.shape[1], state0.size))
        self._pool.rollout(m, self._datas, np.tile(state0, (n, 1)), ctrl,
                           control_spec=int(_CONTROL),
                           initial_warmstart=np.tile(d.qacc_warmstart, (n, 1)), state=out)
        return out

    def _env_steps(self, plan: np.ndarray) -> np.ndarray:
        """``[N, H, 4]`` -> ``[N, L, 4]``, rounded to float32 as the env's actions are."""
        steps = np.clip(plan, -1.0, 1.0).astype(np.float32).astype(np.float64)
        return np.repeat(steps, self.action_repeat, axis=1)

    def predict(self, env: AvidEnv, actions: np.ndarray | torch.Tensor,
                last_only: bool = False) -> dict[str, np.ndarray]:
        """Roll decision sequences ``[N, H, 4]`` out from the live state (env untouched).

        Returns quantities ``[N, L, ...]`` after each of the ``L = H * action_repeat`` env
        steps (``[N, 1, ...]``: the final one, with ``last_only``).
        """
        reader = self._setup(env)
        acts = np.asarray(torch.as_tensor(actions, dtype=torch.float64).numpy())
        if acts.ndim == 2:
            acts = acts[None]
        steps = self._env_steps(acts)
        n, L, _ = steps.shape
        states = self._rollout(env, steps)
        sub = states.shape[1] // L
        idx = np.arange(L - 1 if last_only else 0, L)
        rows = states[:, sub * (idx + 1) - 1]
        grip = steps[:, idx, 3] > 0
        q = reader.read(rows.reshape(-1, rows.shape[-1]), grip.reshape(-1))
        return {k: v.reshape(n, len(idx), *v.shape[1:]) for k, v in q.items()}

    # --------------------------------------------------------------------------- plan
    def plan(self, env: AvidEnv, stage: int) -> np.ndarray:
        """Optimised decision sequence ``[H, 4]`` (the elite mean) towards ``stage``."""
        H, N, K = self.horizon, self.num_candidates, self.num_elites
        params = _task_params(env)
        mean = np.zeros((H, 4))
        if self.warm_start and self._prev_plan is not None:
            mean[:-1] = self._prev_plan[1:]
        std = np.full((H, 4), self.init_std)
        best = -np.inf
        for _ in range(self.iterations):
            cand = mean + std * self.rng.standard_normal((N, H, 4))
            if self.keep_mean:
                cand[0] = mean
            np.clip(cand, -1.0, 1.0, out=cand)
            q = self.predict(env, cand, last_only=self.reward_on == "last")
            reward = shaped_reward(env.task_name, q, stage, **params)
            scores = np.nan_to_num(reward.sum(-1), nan=-np.inf)
            elite = np.argpartition(-scores, K - 1)[:K]
            best = float(scores[elite].max())
            mean = cand[elite].mean(0)
            std = np.maximum(cand[elite].std(0, ddof=1 if K > 1 else 0), self.min_std)
        plan = np.clip(mean, -1.0, 1.0)
        self._prev_plan = plan.copy()
        self.last_plan, self.last_score = plan, best
        return plan

    def act(self, env: AvidEnv, stage: int) -> torch.Tensor:
        """First action ``float32 [4]`` of a fresh plan (or the held one, action repeat)."""
        if self._calls % self.action_repeat == 0 or self._cached_action is None:
            self._cached_action = self.plan(env, stage)[0].copy()
            self._calls = 0
        self._calls += 1
        return torch.as_tensor(self._cached_action, dtype=torch.float32).clone()
