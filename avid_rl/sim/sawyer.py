"""A Sawyer-kinematics 7-DoF arm with a two-finger parallel gripper, from primitives.

Link offsets and joint axes follow Rethink Robotics' published Sawyer URDF (joint origins
``right_j0`` .. ``right_j6`` and the hand flange); only those lengths are used, the shapes
are capsules and cylinders drawn here in Sawyer colours (red links, black joints, grey
base and pedestal).

Control is end-effector velocity through a mocap weld: the task moves a mocap body (in
the arena, since MuJoCo only allows mocap bodies as fixed children of the world) by
``action * max_speed * dt`` each physics substep, clipped to the workspace, and a weld
equality pulls the gripper onto it with the gripper pointing straight down. Arm joints are
damped and gravity-compensated (``gravcomp``), so the chain follows the hand without
sagging or oscillating, and grasping stays contact physics: the fingers are slide joints
driven by position actuators with a bounded force, and the cup is held by friction.
"""

from __future__ import annotations

import mujoco
import numpy as np
from dm_control import composer, mjcf

# Sawyer URDF joint origins (xyz, rpy) of right_j0..right_j6 and the hand flange.
SAWYER_JOINTS = [
    ((0.0, 0.0, 0.08), (0.0, 0.0, 0.0)),
    ((0.081, 0.05, 0.237), (-np.pi / 2, np.pi / 2, 0.0)),
    ((0.0, -0.14, 0.1425), (np.pi / 2, 0.0, 0.0)),
    ((0.0, -0.042, 0.26), (-np.pi / 2, 0.0, 0.0)),
    ((0.0, -0.125, -0.1265), (np.pi / 2, 0.0, 0.0)),
    ((0.0, 0.031, 0.275), (-np.pi / 2, 0.0, 0.0)),
    ((0.0, -0.11, 0.1053), (-np.pi / 2, -0.17453, np.pi)),
]
HAND_FLANGE = (0.0, 0.0, 0.0245)
JOINT_RANGES = [(-3.05, 3.05), (-3.8, 2.27), (-3.04, 3.04), (-3.04, 3.04), (-2.98, 2.98),
                (-2.98, 2.98), (-4.71, 4.71)]
# Rethink's "neutral" pose: the seed and null-space target of the reset IK.
NEUTRAL = np.array([0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161])
LINK_RADII = [0.065, 0.06, 0.055, 0.05, 0.045, 0.04, 0.035]

TCP_OFFSET = 0.09  # tool centre point below the flange (between the finger pads)
FINGER_OPEN = 0.05  # inner face distance from the centre line when open (the lab's; a
#                    task's ``finger_open`` widens it: 2 cm of clearance a side of the cup)
FINGER_OPEN_RANGE = (0.04, 0.08)  # the openings a task may ask for (m)
FINGER_WIDTH = 0.026  # each pad's width across the grip (y), the lab's; a task's
#                       ``finger_width`` widens it: the cup is held off the axis that far
FINGER_WIDTH_RANGE = (0.02, 0.10)  # the pad widths a task may ask for (m)
PAD_BELOW_TCP = 0.024  # the finger pads reach this far below the tcp
FINGER_CLOSED_TARGET = -0.006  # position target when closing (limit is 0), sets the force
FINGER_KP = 500.0
DOWN_QUAT = np.array([0.0, 1.0, 0.0, 0.0])  # gripper z (approach) along world -z

RED = [0.62, 0.06, 0.06, 1]
BLACK = [0.06, 0.06, 0.06, 1]
GREY = [0.55, 0.55, 0.58, 1]
# Fingers wear a visual-only sleeve in a colour nothing else in the lab has, wider than the
# pad on its outer side: at 64x64 the grey pads were ~1 px wide and the world model's latent
# did not record the gripper's opening at all (held-out R^2 of the finger opening ~0).
FINGER_MARK = [0.9, 0.1, 0.85, 1]
FINGER_MARK_HALF_WIDTH = 0.012


def rpy_to_quat(rpy) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw -> MuJoCo quaternion (w, x, y, z)."""
    r, p, y = rpy
    cr, sr = np.cos(r / 2), np.sin(r / 2)
    cp, sp = np.cos(p / 2), np.sin(p / 2)
    cy, sy = np.cos(y / 2), np.sin(y / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


class Sawyer(composer.Entity):
    """Arm + gripper. ``install(arena)`` adds the mocap target and the weld."""

    def _build(self, base_pos=(0.0, 0.62, -0.12), base_yaw: float = -np.pi / 2,
               finger_open: float = FINGER_OPEN, finger_width: float = FINGER_WIDTH) -> None:
        lo, hi = FINGER_OPEN_RANGE
        if not lo <= float(finger_open) <= hi:
            raise ValueError(f"finger_open must be in [{lo}, {hi}] m (each open finger's inner "
                             f"face from the centre line; the cup's radius is 0.03), got "
                             f"{finger_open!r}")
        lo, hi = FINGER_WIDTH_RANGE
        if not lo <= float(finger_width) <= hi:
            raise ValueError(f"finger_width must be in [{lo}, {hi}] m (each pad's width across "
                             f"the grip; the lab's is {FINGER_WIDTH}), got {finger_width!r}")
        self.finger_open = float(finger_open)
        self.finger_width = float(finger_width)
        root = mjcf.RootElement(model="sawyer")
        self._mjcf_root = root
        root.default.joint.damping = 4.0
        root.default.joint.armature = 0.05
        quat = [np.cos(base_yaw / 2), 0, 0, np.sin(base_yaw / 2)]
        base = root.worldbody.add("body", name="base", pos=list(base_pos), quat=quat)
        base.add("geom", name="pedestal", type="cylinder", size=[0.11, 0.37],
                 pos=[0, 0, -0.37], rgba=[0.25, 0.25, 0.27, 1], contype=0, conaffinity=0)
        base.add("geom", name="base_geom", type="cylinder", size=[0.085, 0.04],
                 pos=[0, 0, 0.04], rgba=GREY, contype=0, conaffinity=0)
        parent = base
        self._joints = []
        self._links = []
        for i, ((xyz, rpy), (lo, hi)) in enumerate(zip(SAWYER_JOINTS, JOINT_RANGES,
                                                       strict=True)):
            link = parent.add("body", name=f"l{i}", pos=list(xyz), quat=rpy_to_quat(rpy).tolist(),
                              gravcomp=1)
            joint = link.add("joint", name=f"j{i}", type="hinge", axis=[0, 0, 1],
                             range=[lo, hi], limited=True)
            link.add("geom", name=f"l{i}_joint", type="cylinder",
                     size=[LINK_RADII[i] + 0.004, 0.035], rgba=BLACK, mass=0.05,
                     contype=0, conaffinity=0)
            child_xyz = SAWYER_JOINTS[i + 1][0] if i + 1 < len(SAWYER_JOINTS) else HAND_FLANGE
            link.add("geom", name=f"l{i}_link", type="capsule", size=[LINK_RADII[i]],
                     fromto=[0, 0, 0, *child_xyz], rgba=RED, mass=0.6, contype=0,
                     conaffinity=0)
            self._joints.append(joint)
            self._links.append(link)
            parent = link
        gripper = parent.add("body", name="gripper", pos=list(HAND_FLANGE), gravcomp=1)
        self._gripper = gripper
        gripper.add("geom", name="flange", type="cylinder", size=[0.032, 0.012],
                    pos=[0, 0, 0.012], rgba=GREY, mass=0.1, contype=0, conaffinity=0)
        palm_half = max(0.062, self.finger_open + 0.012)  # wide enough for the open fingers
        gripper.add("geom", name="palm", type="box", size=[palm_half, 0.02, 0.014],
                    pos=[0, 0, 0.036], rgba=BLACK, mass=0.2, friction=[1.0, 0.01, 0.001],
                    contype=1, conaffinity=1)
        self._fingers = []
        self._finger_joints = []
        for side in (-1, 1):
            name = "finger_left" if side < 0 else "finger_right"
            finger = gripper.add("body", name=name, pos=[0, 0, 0.05], gravcomp=1)
            joint = finger.add("joint", name=f"{name}_slide", type="slide",
                               axis=[side, 0, 0], range=[0.0, self.finger_open + 0.002],
                               limited=True, damping=5.0, armature=0.01)
            finger.add("geom", name=f"{name}_pad", type="box",
                       size=[0.007, self.finger_width / 2, 0.032],
                       pos=[side * 0.007, 0, 0.032], rgba=GREY, mass=0.05,
                       friction=[1.6, 0.02, 0.002], condim=4, solref=[0.01, 1],
                       contype=1, conaffinity=1)
            # inner face flush with the pad's (it never shows inside the cup), outer face wider
            finger.add("geom", name=f"{name}_mark", type="box",
                       size=[FINGER_MARK_HALF_WIDTH, self.finger_width / 2 + 0.002, 0.030],
                       pos=[side * FINGER_MARK_HALF_WIDTH, 0, 0.032], rgba=FINGER_MARK,
                       mass=0.0, contype=0, conaffinity=0)
            self._fingers.append(finger)
            self._finger_joints.append(joint)
        self._tcp = gripper.add("site", name="tcp", pos=[0, 0, TCP_OFFSET], size=[0.006],
                                rgba=[0, 0, 0, 0])
        self._actuators = [
            root.actuator.add("position", name=f"{j.name}_act", joint=j, kp=FINGER_KP,
                              ctrlrange=[FINGER_CLOSED_TARGET, self.finger_open + 0.002],
                              ctrllimited=True, forcerange=[-20, 20], forcelimited=True)
            for j in self._finger_joints
        ]
        root.contact.add("exclude", body1=self._fingers[0], body2=self._fingers[1])
        self._mocap = None

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root

    @property
    def joints(self) -> list:
        return self._joints

    @property
    def finger_joints(self) -> list:
        return self._finger_joints

    @property
    def tcp(self) -> mjcf.Element:
        return self._tcp

    @property
    def mocap(self) -> mjcf.Element:
        return self._mocap

    def install(self, arena: composer.Arena) -> None:
        """Attach to ``arena`` and add the mocap target + weld (must be world children)."""
        arena.attach(self)
        self._mocap = arena.mjcf_model.worldbody.add(
            "body", name="sawyer_target", mocap=True, pos=[0, 0.1, 0.3],
            quat=DOWN_QUAT.tolist())
        arena.mjcf_model.equality.add(
            "weld", name="sawyer_weld", body1=self._mocap, body2=self._gripper,
            relpose=[0, 0, -TCP_OFFSET, 1, 0, 0, 0], solref=[0.02, 1])

    # --- state ----------------------------------------------------------------------
    def tcp_pos(self, physics) -> np.ndarray:
        return np.array(physics.bind(self._tcp).xpos, dtype=np.float64)

    def finger_opening(self, physics) -> float:
        """Mean inner-face distance from the centre line (m)."""
        return float(np.mean(physics.bind(self._finger_joints).qpos))

    def grip_closure(self, physics) -> float:
        """0 fully open .. 1 fingers touching."""
        return float(np.clip(1.0 - self.finger_opening(physics) / self.finger_open, 0.0, 1.0))

    def set_grip(self, physics, close: bool) -> None:
        physics.bind(self._actuators).ctrl = (FINGER_CLOSED_TARGET if close
                                              else self.finger_open)

    def set_target(self, physics, pos) -> None:
        physics.bind(self._mocap).mocap_pos = np.asarray(pos, float)
        physics.bind(self._mocap).mocap_quat = DOWN_QUAT

    def target_pos(self, physics) -> np.ndarray:
        return np.array(physics.bind(self._mocap).mocap_pos, dtype=np.float64)

    def set_fingers(self, physics, opening: float) -> None:
        physics.bind(self._finger_joints).qpos = opening
        physics.bind(self._finger_joints).qvel = 0.0

    def place_tcp(self, physics, pos, seed=None, iters: int = 60) -> float:
        """Solve IK so the gripper points down with its tcp at ``pos``; set the mocap there.

        Damped least squares on the 7 arm joints with a null-space pull towards the
        neutral pose (keeps the elbow up). Returns the final position error (m).
        """
        model, data = physics.model.ptr, physics.data.ptr
        qadr = np.array([physics.model.jnt_qposadr[i] for i in physics.bind(self._joints)
                         .element_id])
        dadr = np.array([physics.model.jnt_dofadr[i] for i in physics.bind(self._joints)
                         .element_id])
        site_id = physics.bind(self._tcp).element_id
        lo = np.array([r[0] for r in JOINT_RANGES])
        hi = np.array([r[1] for r in JOINT_RANGES])
        q = np.array(NEUTRAL if seed is None else seed, dtype=np.float64)
        target = np.asarray(pos, float)
        target_mat = np.zeros(9)
        mujoco.mju_quat2Mat(target_mat, DOWN_QUAT)
        target_mat = target_mat.reshape(3, 3)
        jacp = np.zeros((3, model.nv))
        jacr = np.zeros((3, model.nv))
        err_norm = np.inf
        for _ in range(iters):
            data.qpos[qadr] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            cur = data.site_xpos[site_id]
            mat = data.site_xmat[site_id].reshape(3, 3)
            e_pos = target - cur
            e_rot = 0.5 * sum(np.cross(mat[:, k], target_mat[:, k]) for k in range(3))
            err = np.concatenate([e_pos, e_rot])
            err_norm = float(np.linalg.norm(e_pos))
            if err_norm < 1e-4 and np.linalg.norm(e_rot) < 1e-3:
                break
            mujoco.mj_jacSite(model, data, jacp, jacr, site_id)
            jac = np.vstack([jacp[:, dadr], jacr[:, dadr]])
            jjt = jac @ jac.T + 1e-4 * np.eye(6)
            dq = jac.T @ np.linalg.solve(jjt, err)
            null = np.eye(7) - np.linalg.pinv(jac) @ jac
            dq += null @ (0.1 * (NEUTRAL - q))
            q = np.clip(q + dq, lo, hi)
        data.qpos[qadr] = q
        data.qvel[dadr] = 0.0
        self.set_target(physics, target)
        return err_norm
