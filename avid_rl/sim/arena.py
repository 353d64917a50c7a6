"""The lab arena: floor, table, lights and the one fixed camera.

The table surface is the plane z = 0; the robot (or the person) stands behind the table
(+y) and the camera looks at the workspace from the front (-y) and above. Each task frames
the camera on its own props (``CAMERA_FRAMINGS``; the tasks never share a scene): one
framing for both would have to span cabinet and machine, about 0.7 m of table, and leave
the cup under 5 px wide at 64x64. A framing is the tightest that
keeps every object a stage predicate needs inside the image with a pixel to spare (cup
start ranges, machine with slot and button, cabinet with its top and the drawer fully
open, gripper at the start heights and over the button); ``project_points`` checks it.
Shadows are off by default: on a CPU (Mesa llvmpipe) a shadow map costs many times the
whole frame.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from dm_control import composer, mjcf

TABLE_HALF = (0.62, 0.42)
TABLE_CENTRE_Y = 0.1


class CameraFraming(NamedTuple):
    """Camera position, the point it looks at (world, m) and vertical field of view (deg)."""

    pos: tuple[float, float, float]
    target: tuple[float, float, float]
    fovy: float


# Both look 50 deg down from straight in front (no yaw, no roll) with fovy 30: a longer
# lens from further back keeps near and far objects at similar scale. Found by maximising
# the cup's smallest projected width subject to the objects above staying a pixel inside.
COFFEE_CAMERA = CameraFraming(pos=(0.105, -0.754, 1.116), target=(0.105, 0.099, 0.1),
                              fovy=30.0)
CUP_RETRIEVAL_CAMERA = CameraFraming(pos=(-0.06, -0.69, 1.009), target=(-0.06, 0.073, 0.1),
                                     fovy=30.0)
CAMERA_FRAMINGS = {"coffee": COFFEE_CAMERA, "cup_retrieval": CUP_RETRIEVAL_CAMERA,
                   "reach": COFFEE_CAMERA}  # reach is the coffee scene


def framing_pitch(framing: CameraFraming) -> float:
    """How far (deg) ``framing`` looks down from the horizontal."""
    d = np.subtract(framing.target, framing.pos)
    return float(np.degrees(np.arctan2(-d[2], np.hypot(d[0], d[1]))))


def pitched(framing: CameraFraming, pitch: float) -> CameraFraming:
    """``framing`` swung about its target to look ``pitch`` deg down, from the same distance.

    Same target, distance, field of view and azimuth: the scene stays centred and at about
    the same scale, only the view angle changes (a probe of what a steeper or flatter camera
    tells apart; ``task.sim.camera_pitch``)."""
    if not 5.0 <= float(pitch) <= 85.0:
        raise ValueError(f"camera_pitch must be in [5, 85] deg down from the horizontal, got "
                         f"{pitch!r}")
    d = np.subtract(framing.pos, framing.target)
    dist, azimuth = float(np.linalg.norm(d)), float(np.arctan2(d[1], d[0]))
    p = np.radians(float(pitch))
    offset = dist * np.array([np.cos(p) * np.cos(azimuth), np.cos(p) * np.sin(azimuth),
                              np.sin(p)])
    pos = tuple(float(v) for v in np.asarray(framing.target) + offset)
    return CameraFraming(pos=pos, target=framing.target, fovy=framing.fovy)


def zoomed(framing: CameraFraming, fovy: float) -> CameraFraming:
    """``framing`` with another vertical field of view (deg), same position and target.

    A narrower lens makes everything near the target larger in the 64x64 image and moves
    objects near the edges out of it (a probe of what a larger goal in pixels buys;
    ``task.sim.camera_fovy``)."""
    if not 5.0 <= float(fovy) <= 90.0:
        raise ValueError(f"camera_fovy must be in [5, 90] deg, got {fovy!r}")
    return CameraFraming(pos=framing.pos, target=framing.target, fovy=float(fovy))


def aimed(framing: CameraFraming, target) -> CameraFraming:
    """``framing`` moved parallel to itself to look at ``target`` (world, m): same view
    direction, distance and lens (with ``zoomed``, a probe centred on one part of the scene;
    ``task.sim.camera_target``)."""
    target = tuple(float(v) for v in target)
    if len(target) != 3 or not np.all(np.isfinite(target)):
        raise ValueError(f"camera_target must be 3 finite numbers (x, y, z in m), got {target!r}")
    shift = np.subtract(target, framing.target)
    pos = tuple(float(v) for v in np.add(framing.pos, shift))
    return CameraFraming(pos=pos, target=target, fovy=framing.fovy)


def look_at_xyaxes(pos, target) -> list[float]:
    """MuJoCo camera ``xyaxes`` for a camera at ``pos`` looking at ``target`` (z up)."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    x_axis = np.cross(forward, [0.0, 0.0, 1.0])
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(x_axis, forward)
    return [*x_axis.tolist(), *y_axis.tolist()]


def project_points(physics, camera, points, image_size: int) -> np.ndarray:
    """Pixel coordinates (u right, v down; (N, 2)) of world ``points`` seen by ``camera``.

    Uses the compiled camera's pose (``xpos``/``xmat``) and ``fovy`` the way MuJoCo's
    renderer does (square image, pixel centres at +0.5), so tests and benchmarks can check
    what is in frame without rendering. Points behind the camera come back as NaN.
    """
    cam = physics.bind(camera)
    pos = np.asarray(cam.xpos, dtype=np.float64)
    mat = np.asarray(cam.xmat, dtype=np.float64).reshape(3, 3)  # columns: right, up, back
    local = (np.atleast_2d(np.asarray(points, dtype=np.float64)) - pos) @ mat
    depth = -local[:, 2]
    focal = image_size / 2 / np.tan(np.deg2rad(float(cam.fovy)) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = image_size / 2 + focal * local[:, 0] / depth
        v = image_size / 2 - focal * local[:, 1] / depth
    uv = np.stack([u, v], axis=1)
    uv[depth <= 0] = np.nan
    return uv


class LabArena(composer.Arena):
    """Floor, table, two lights and the ``front`` camera placed by ``framing``."""

    def _build(self, name: str = "lab", shadows: bool = False,
               framing: CameraFraming = COFFEE_CAMERA,
               table_friction: float | None = None) -> None:
        super()._build(name=name)
        root = self._mjcf_root
        root.compiler.angle = "radian"
        root.visual.quality.shadowsize = 2048 if shadows else 0
        root.visual.headlight.ambient = [0.35, 0.35, 0.35]
        root.visual.headlight.diffuse = [0.35, 0.35, 0.35]
        root.visual.headlight.specular = [0.0, 0.0, 0.0]
        root.visual.map.znear = 0.05
        root.worldbody.add("light", name="key", pos=[0.3, -0.6, 1.6], dir=[-0.2, 0.4, -1.0],
                           diffuse=[0.55, 0.55, 0.55], specular=[0.1, 0.1, 0.1],
                           castshadow=shadows, directional=False)
        root.worldbody.add("light", name="fill", pos=[-0.6, 0.2, 1.4], dir=[0.4, 0.0, -1.0],
                           diffuse=[0.25, 0.25, 0.25], specular=[0, 0, 0], castshadow=False)
        root.worldbody.add("geom", name="floor", type="plane", size=[2.5, 2.5, 0.1],
                           pos=[0, 0, -0.75], rgba=[0.32, 0.34, 0.38, 1], contype=0,
                           conaffinity=0)
        hx, hy = TABLE_HALF
        # MuJoCo takes the larger of two geoms' frictions, so the cup's 1.2 sets the cup on
        # the table; ``table_friction`` (a probe of a smoother table) gives the table the
        # higher priority, so its own value sets every contact with it (the grip's pads
        # against the cup keep theirs)
        sliding, priority = ((1.0, {}) if table_friction is None
                             else (float(table_friction), {"priority": 1}))
        root.worldbody.add("geom", name="table", type="box", size=[hx, hy, 0.025],
                           pos=[0, TABLE_CENTRE_Y, -0.025], rgba=[0.78, 0.76, 0.7, 1],
                           friction=[sliding, 0.005, 0.0001], contype=1, conaffinity=1,
                           **priority)
        for i, (sx, sy) in enumerate([(-1, -1), (-1, 1), (1, -1), (1, 1)]):
            root.worldbody.add("geom", name=f"leg{i}", type="box", size=[0.03, 0.03, 0.36],
                               pos=[sx * (hx - 0.05), TABLE_CENTRE_Y + sy * (hy - 0.05), -0.41],
                               rgba=[0.45, 0.42, 0.38, 1], contype=0, conaffinity=0)
        # back wall: a plain backdrop so the frame has no horizon clutter
        root.worldbody.add("geom", name="backdrop", type="box", size=[2.0, 0.01, 1.2],
                           pos=[0, 1.2, 0.3], rgba=[0.62, 0.66, 0.72, 1], contype=0,
                           conaffinity=0)
        self.framing = CameraFraming(*framing)
        self._camera = root.worldbody.add(
            "camera", name="front", pos=list(self.framing.pos),
            xyaxes=look_at_xyaxes(self.framing.pos, self.framing.target),
            fovy=float(self.framing.fovy))

    @property
    def camera(self) -> mjcf.Element:
        """The ``front`` camera element (bind it to read its compiled pose)."""
        return self._camera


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
