"""The lab arena: floor, table, lights and the one fixed camera.

The table surface is the plane z = 0; the robot stands behind the table (+y) and the
camera looks at the workspace from the front (-y), slightly above, so arm, gripper, cup,
coffee machine and drawer all show at 64x64. Shadows are off by default: on a CPU
(Mesa llvmpipe) a shadow map costs many times the whole frame.
"""

from __future__ import annotations

import numpy as np
from dm_control import composer, mjcf

TABLE_HALF = (0.62, 0.42)
TABLE_CENTRE_Y = 0.1
CAMERA_POS = (0.0, -0.75, 1.1)
CAMERA_TARGET = (0.0, 0.16, 0.2)


def look_at_xyaxes(pos, target) -> list[float]:
    """MuJoCo camera ``xyaxes`` for a camera at ``pos`` looking at ``target`` (z up)."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    x_axis = np.cross(forward, [0.0, 0.0, 1.0])
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(x_axis, forward)
    return [*x_axis.tolist(), *y_axis.tolist()]


class LabArena(composer.Arena):
    """Floor, table, two lights and the ``front`` camera."""

    def _build(self, name: str = "lab", shadows: bool = False, fovy: float = 45.0) -> None:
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
        root.worldbody.add("geom", name="table", type="box", size=[hx, hy, 0.025],
                           pos=[0, TABLE_CENTRE_Y, -0.025], rgba=[0.78, 0.76, 0.7, 1],
                           friction=[1.0, 0.005, 0.0001], contype=1, conaffinity=1)
        for i, (sx, sy) in enumerate([(-1, -1), (-1, 1), (1, -1), (1, 1)]):
            root.worldbody.add("geom", name=f"leg{i}", type="box", size=[0.03, 0.03, 0.36],
                               pos=[sx * (hx - 0.05), TABLE_CENTRE_Y + sy * (hy - 0.05), -0.41],
                               rgba=[0.45, 0.42, 0.38, 1], contype=0, conaffinity=0)
        # back wall: a plain backdrop so the frame has no horizon clutter
        root.worldbody.add("geom", name="backdrop", type="box", size=[2.0, 0.01, 1.2],
                           pos=[0, 1.2, 0.3], rgba=[0.62, 0.66, 0.72, 1], contype=0,
                           conaffinity=0)
        self._camera = root.worldbody.add("camera", name="front", pos=list(CAMERA_POS),
                                          xyaxes=look_at_xyaxes(CAMERA_POS, CAMERA_TARGET),
                                          fovy=fovy)

    @property
    def camera(self) -> mjcf.Element:
        return self._camera
