"""A kinematic human arm (sleeved upper arm, forearm, hand with fingers) reaching in.

The arm is driven by the same 4-D action as the robot: (dx, dy, dz) moves the hand's
grasp point with a velocity, grip > 0 curls the fingers. Poses are written straight into
``qpos`` every physics substep (each segment rides three slide joints and a ball joint
under a static frame, gravity-compensated and collision-free), so the arm never fights the
physics. AVID translates by recolouring, not by moving limbs, so the arm copies the
Sawyer's layout: the shoulder sits behind the table where the Sawyer's shoulder is, the
elbow comes from two-link IK and points up (as the Sawyer's elbow does) and the hand points
steeply down, like the gripper. The segments are longer and thicker than an adult's, so
the arm reaches everything the tasks use from the robot's shoulder and covers about as many
pixels as the Sawyer for the same hand position; past its reach (far workspace corners)
the shoulder leans in along the reach instead of the arm coming apart. What the hand
grasps it carries kinematically (see ``embodiments.py``). Skin tone, sleeve colour and the
shoulder's exact spot are re-drawn per episode via ``randomize_look``.
"""

from __future__ import annotations

import mujoco
import numpy as np
from dm_control import composer, mjcf

UPPER_ARM = 0.42
FOREARM = 0.40
# Sawyer joint j1 (its shoulder) is at about (0.03, 0.53, 0.20), j2 at (0.15, 0.45, 0.30)
SHOULDER_POS = np.array([0.04, 0.52, 0.28])  # world; jittered +-3 cm per episode
SHOULDER_JITTER = 0.03
ELBOW_POLE = np.array([-0.9, 0.0, 1.0])  # elbow up and out to the person's right (-x)
MAX_STRETCH = 0.97  # shoulder->wrist at most this fraction of the arm; beyond, lean in
EE_IN_HAND = np.array([0.085, 0.0, -0.03])  # grasp point in the hand frame (x forward)
HAND_PITCH = 1.05  # rad the hand points below the horizontal shoulder->hand heading
GRIP_RATE = 8.0  # finger closure units per second

SKIN_LIGHT = np.array([0.96, 0.80, 0.69])
SKIN_DARK = np.array([0.42, 0.27, 0.18])
SLEEVE_COLOURS = np.array([
    [0.15, 0.3, 0.75], [0.1, 0.55, 0.3], [0.45, 0.45, 0.5], [0.5, 0.25, 0.6],
    [0.85, 0.75, 0.2], [0.15, 0.55, 0.65], [0.9, 0.9, 0.92], [0.2, 0.2, 0.22],
])


def _free_like(body: mjcf.Element, name: str) -> list:
    """Three slides + a ball: a free pose that MuJoCo allows below a static frame."""
    joints = [body.add("joint", name=f"{name}_t{ax}", type="slide", axis=axis, damping=0,
                       limited=False)
              for ax, axis in zip("xyz", np.eye(3).tolist(), strict=True)]
    joints.append(body.add("joint", name=f"{name}_rot", type="ball", damping=0))
    return joints


def _mat_to_quat(mat: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat, dtype=np.float64).reshape(9))
    return quat


def _frame_z_along(direction: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """Rotation matrix whose z axis is ``direction`` and x axis is closest to ``hint``."""
    z = direction / np.linalg.norm(direction)
    x = hint - hint.dot(z) * z
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0, 0]) - z[0] * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


class HumanArm(composer.Entity):
    """Kinematic right arm. ``set_pose(physics, ee, closure)`` poses it."""

    def _build(self) -> None:
        root = mjcf.RootElement(model="human")
        self._mjcf_root = root
        root.default.geom.contype = 0
        root.default.geom.conaffinity = 0
        root.default.geom.mass = 0.05
        self._segments = {}
        self._seg_joints = {}
        self._skin_geoms = []
        self._sleeve_geoms = []
        upper = root.worldbody.add("body", name="upper_arm", gravcomp=1)
        self._seg_joints["upper_arm"] = _free_like(upper, "upper_arm")
        # z runs shoulder -> elbow; a rounded shoulder closes the sleeve behind the table.
        self._sleeve_geoms.append(upper.add(
            "geom", name="sleeve_upper", type="capsule", size=[0.06],
            fromto=[0, 0, -0.04, 0, 0, UPPER_ARM], rgba=[0.2, 0.3, 0.7, 1]))
        self._sleeve_geoms.append(upper.add(
            "geom", name="shoulder", type="sphere", size=[0.07], pos=[0, 0, -0.03],
            rgba=[0.2, 0.3, 0.7, 1]))
        fore = root.worldbody.add("body", name="forearm", gravcomp=1)
        self._seg_joints["forearm"] = _free_like(fore, "forearm")
        self._sleeve_geoms.append(fore.add(
            "geom", name="sleeve_cuff", type="capsule", size=[0.055],
            fromto=[0, 0, 0, 0, 0, FOREARM * 0.6], rgba=[0.2, 0.3, 0.7, 1]))
        self._skin_geoms.append(fore.add(
            "geom", name="forearm_skin", type="capsule", size=[0.045],
            fromto=[0, 0, FOREARM * 0.55, 0, 0, FOREARM], rgba=[0.9, 0.7, 0.6, 1]))
        hand = root.worldbody.add("body", name="hand", gravcomp=1)
        self._seg_joints["hand"] = _free_like(hand, "hand")
        # hand frame: x forward (fingers), y to the thumb side, z the back of the hand
        self._skin_geoms.append(hand.add(
            "geom", name="palm", type="box", size=[0.045, 0.042, 0.014], pos=[0.045, 0, 0],
            rgba=[0.9, 0.7, 0.6, 1]))
        self._finger_joints = []
        for i, y in enumerate((-0.03, -0.01, 0.01, 0.03)):
            finger = hand.add("body", name=f"finger{i}", pos=[0.088, y, 0])
            self._finger_joints.append(finger.add("joint", name=f"finger{i}_curl",
                                                  type="hinge", axis=[0, 1, 0]))
            self._skin_geoms.append(finger.add(
                "geom", name=f"finger{i}_geom", type="capsule", size=[0.0085],
                fromto=[0, 0, 0, 0.065 - 0.01 * abs(i - 1.5), 0, 0], rgba=[0.9, 0.7, 0.6, 1]))
        thumb = hand.add("body", name="thumb", pos=[0.03, 0.045, -0.005],
                         euler=[0, 0, 0.7])
        self._thumb_joint = thumb.add("joint", name="thumb_curl", type="hinge",
                                      axis=[1, 0, 0])
        self._skin_geoms.append(thumb.add(
            "geom", name="thumb_geom", type="capsule", size=[0.01],
            fromto=[0, 0, 0, 0.05, 0, -0.01], rgba=[0.9, 0.7, 0.6, 1]))
        self._ee = hand.add("site", name="ee", pos=EE_IN_HAND.tolist(), size=[0.006],
                            rgba=[0, 0, 0, 0])
        self.shoulder = SHOULDER_POS.copy()

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root

    @property
    def ee_site(self) -> mjcf.Element:
        return self._ee

    def randomize_look(self, physics, random_state: np.random.RandomState,
                       skin_range=(0.0, 1.0)) -> None:
        """Draw a skin tone (light..dark, within ``skin_range``), a sleeve and the shoulder."""
        t = random_state.uniform(*skin_range)
        skin = (1 - t) * SKIN_LIGHT + t * SKIN_DARK
        sleeve = SLEEVE_COLOURS[random_state.randint(len(SLEEVE_COLOURS))]
        sleeve = np.clip(sleeve + random_state.uniform(-0.06, 0.06, 3), 0, 1)
        physics.bind(self._skin_geoms).rgba = np.append(skin, 1.0)
        physics.bind(self._sleeve_geoms).rgba = np.append(sleeve, 1.0)
        self.shoulder = SHOULDER_POS + random_state.uniform(-SHOULDER_JITTER, SHOULDER_JITTER,
                                                            3)

    def _set_segment(self, physics, name: str, pos: np.ndarray, mat: np.ndarray) -> None:
        joints = physics.bind(self._seg_joints[name])
        qpos = np.concatenate([pos, _mat_to_quat(mat)])
        physics.data.qpos[self._qadr(physics, name)] = qpos
        joints.qvel = 0.0

    def _qadr(self, physics, name: str) -> np.ndarray:
        cache = getattr(self, "_qadr_cache", None)
        if cache is None or cache[0] is not physics.model.ptr:
            adr = {}
            for seg, joints in self._seg_joints.items():
                start = int(np.ravel(physics.bind(joints[0]).qposadr)[0])
                adr[seg] = np.arange(start, start + 7)
            cache = (physics.model.ptr, adr)
            self._qadr_cache = cache
        return cache[1][name]

    def hand_frame(self, ee: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Shoulder position and hand rotation for a grasp point at ``ee``.

        The hand heads away from the shoulder (horizontally) and pitches ``HAND_PITCH``
        down; the grasp point then fixes the wrist. A wrist beyond ``MAX_STRETCH`` of the
        arm's length pulls the shoulder towards it along the same heading (a lean), so the
        hand still lands exactly on ``ee``.
        """
        ee = np.asarray(ee, dtype=np.float64)
        shoulder = np.array(self.shoulder, dtype=np.float64)
        horiz = np.array([ee[0] - shoulder[0], ee[1] - shoulder[1], 0.0])
        if np.linalg.norm(horiz) < 1e-6:
            horiz = np.array([0.0, -1.0, 0.0])  # straight below the shoulder: face the camera
        horiz /= np.linalg.norm(horiz)
        fwd = np.cos(HAND_PITCH) * horiz + np.array([0, 0, -np.sin(HAND_PITCH)])
        up = np.array([0.0, 0.0, 1.0]) - fwd[2] * fwd
        up /= np.linalg.norm(up)
        rot = np.column_stack([fwd, np.cross(up, fwd), up])
        wrist = ee - rot @ EE_IN_HAND
        reach = wrist - shoulder
        longest = MAX_STRETCH * (UPPER_ARM + FOREARM)
        if np.linalg.norm(reach) > longest:
            shoulder = wrist - reach / np.linalg.norm(reach) * longest
        return shoulder, rot

    def set_pose(self, physics, ee, closure: float) -> None:
        """Pose the whole arm so the hand's grasp point is at ``ee``; curl fingers."""
        ee = np.asarray(ee, dtype=np.float64)
        shoulder, hand_rot = self.hand_frame(ee)
        wrist = ee - hand_rot @ EE_IN_HAND
        d_vec = wrist - shoulder
        d = float(np.clip(np.linalg.norm(d_vec), 0.05, UPPER_ARM + FOREARM - 1e-3))
        u = d_vec / np.linalg.norm(d_vec)
        a = (UPPER_ARM**2 - FOREARM**2 + d**2) / (2 * d)
        h = np.sqrt(max(UPPER_ARM**2 - a**2, 0.0))
        pole = ELBOW_POLE - ELBOW_POLE.dot(u) * u
        pole /= np.linalg.norm(pole)
        elbow = shoulder + a * u + h * pole
        self._set_segment(physics, "upper_arm", shoulder,
                          _frame_z_along(elbow - shoulder, pole))
        fore_dir = wrist - elbow
        fore_dir /= np.linalg.norm(fore_dir)
        self._set_segment(physics, "forearm", wrist - FOREARM * fore_dir,
                          _frame_z_along(fore_dir, pole))
        self._set_segment(physics, "hand", wrist, hand_rot)
        c = float(np.clip(closure, 0.0, 1.0))
        physics.bind(self._finger_joints).qpos = 0.25 + 1.25 * c
        physics.bind(self._finger_joints).qvel = 0.0
        physics.bind(self._thumb_joint).qpos = [-(0.2 + 0.9 * c)]
        physics.bind(self._thumb_joint).qvel = 0.0

    def ee_pos(self, physics) -> np.ndarray:
        return np.array(physics.bind(self._ee).xpos, dtype=np.float64)
