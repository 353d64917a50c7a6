"""Oracle translation: render the robot in the very state a human frame shows.

A simulator can do what no real lab can: put the Sawyer's gripper where the human hand
is (IK, gripper pointing down), close it when the hand is closed, copy every object state
(cup pose, drawer opening, button depression, prop positions) and render from the same
camera. The result is the "perfect translation" of a human frame, used for a translation
fidelity metric and an upper-bound ablation.
"""

from __future__ import annotations

import numpy as np
from dm_control import mjcf

from avid_rl.sim.props import CUP_RADIUS, HANDLE_RADIUS


def robot_state_from_human(task, human_physics) -> dict[str, np.ndarray]:
    """Read what a robot frame must copy from a human env's state.

    ``task`` is the human env's task (``env.task``); returns plain float arrays:
    ``ee_pos`` (3), ``grip`` (1, 1 = closed), ``holding_cup`` (1), ``holding_handle`` (1),
    ``cup_qpos`` (7),
    ``drawer_pos`` (1), ``button_pos`` (1) and the props' frame positions.
    """
    if task.embodiment_name != "human":
        raise ValueError(f"robot_state_from_human needs a human env's task, got embodiment "
                         f"{task.embodiment_name!r}")
    emb = task.embodiment
    state = {
        "ee_pos": emb.ee_pos(human_physics),
        "grip": np.array([1.0 if emb.grip(human_physics) >= 0.5 else 0.0]),
        "holding_cup": np.array([float(emb.holding_cup(human_physics))]),
        "holding_handle": np.array([float(emb.holding_handle(human_physics))]),
        "cup_qpos": np.array(human_physics.bind(task.cup.joint).qpos, dtype=np.float64),
        "drawer_pos": np.zeros(1),
        "button_pos": np.zeros(1),
    }
    if task.cabinet is not None:
        state["drawer_pos"] = np.array([task.cabinet.drawer_open(human_physics)])
        state["cabinet_frame"] = _frame_pos(task.cabinet, human_physics)
    if task.machine is not None:
        state["button_pos"] = np.array([task.machine.button_depression(human_physics)])
        state["machine_frame"] = _frame_pos(task.machine, human_physics)
    return state


def paired_state(human_env) -> dict[str, np.ndarray]:
    """What the oracle needs to re-render a human frame as the robot: call it while recording.

    ``human_env`` is a human-embodiment composer env (or an ``AvidEnv`` exposing ``.env``);
    returns :func:`robot_state_from_human`'s arrays as float32 (``ee_pos``, ``grip``,
    ``holding_cup``, ``cup_qpos``, ``drawer_pos``, ``button_pos`` and the props' frame
    positions). Stored per frame under ``keys.PAIRED_STATE`` it makes the frames
    oracle-translatable later, without the human env.
    """
    env = getattr(human_env, "env", human_env)
    state = robot_state_from_human(env.task, env.physics)
    return {k: np.asarray(v, dtype=np.float32) for k, v in state.items()}


def _attachment(entity):
    return mjcf.get_attachment_frame(entity.mjcf_model)


def _frame_pos(entity, physics) -> np.ndarray:
    return np.array(physics.bind(_attachment(entity)).pos, dtype=np.float64)


def apply_robot_state(robot_env, state: dict[str, np.ndarray]) -> float:
    """Write ``state`` into a robot env's physics (no stepping); returns the IK error (m)."""
    task = robot_env.task
    if task.embodiment_name != "robot":
        raise ValueError(f"apply_robot_state needs a robot env, got embodiment "
                         f"{task.embodiment_name!r}")
    physics = robot_env.physics
    if "machine_frame" in state:
        if task.machine is None:
            raise ValueError("state has a coffee machine but the robot env's task has none")
        physics.bind(_attachment(task.machine)).pos = state["machine_frame"]
        jnt = physics.bind(task.machine.button_joint)
        jnt.qpos = [-float(state["button_pos"][0])]
        jnt.qvel = [0.0]
    if "cabinet_frame" in state:
        if task.cabinet is None:
            raise ValueError("state has a drawer cabinet but the robot env's task has none")
        physics.bind(_attachment(task.cabinet)).pos = state["cabinet_frame"]
        task.cabinet.set_drawer_open(physics, float(state["drawer_pos"][0]))
    cup = physics.bind(task.cup.joint)
    cup.qpos = state["cup_qpos"]
    cup.qvel = np.zeros(6)
    arm = task.embodiment.arm
    err = arm.place_tcp(physics, state["ee_pos"])
    closed = bool(state["grip"][0] >= 0.5)
    if closed and bool(state["holding_cup"][0]):
        opening = CUP_RADIUS
    elif closed and bool(state.get("holding_handle", [0.0])[0]):
        opening = HANDLE_RADIUS
    else:
        opening = 0.0 if closed else arm.finger_open
    arm.set_fingers(physics, opening)
    arm.set_grip(physics, closed)
    physics.forward()
    return err


def render_paired(robot_env, human_env) -> np.ndarray:
    """Render ``robot_env`` in ``human_env``'s current state: uint8 (H, W, 3).

    Overwrites the robot env's physics state (reset it before stepping it again).
    """
    if robot_env.task.NAME != human_env.task.NAME:
        raise ValueError(f"tasks differ: robot env runs {robot_env.task.NAME!r}, human env "
                         f"{human_env.task.NAME!r}")
    state = robot_state_from_human(human_env.task, human_env.physics)
    apply_robot_state(robot_env, state)
    return robot_env.task.camera.render(robot_env.physics)
