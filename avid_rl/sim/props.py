"""Props built from MuJoCo primitives: cup, coffee machine, drawer cabinet.

All sizes are in metres with the table surface at z = 0. Each prop is a composer
``Entity`` whose MJCF root frame sits on the table at its (x, y) position; the task moves
the frame (``set_pose``) for per-episode jitter. Colours are chosen to stay distinct at
64x64: blue cup, dark-grey machine with a green button, brown cabinet with a light drawer.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from dm_control import composer, mjcf

# Collision geoms of props, the table and the gripper use contype/conaffinity 1; purely
# visual geoms use 0 so they cost nothing in collision detection.
SOLID = {"contype": 1, "conaffinity": 1}
VISUAL = {"contype": 0, "conaffinity": 0}

CUP_RADIUS = 0.03
CUP_HEIGHT = 0.08
CUP_GRASP_HEIGHT = 0.052  # where fingers grasp the cup, above its bottom (its grasp site)
CUP_MASS = 0.1
HANDLE_RADIUS = 0.011


class Cup(composer.Entity):
    """A mug: a free cylinder body (the part fingers grasp) with a visual handle."""

    def _build(self, rgba: tuple = (0.15, 0.45, 0.95, 1.0)) -> None:
        self._mjcf_root = mjcf.RootElement(model="cup")
        # Geoms live in the worldbody: ``arena.add_free_entity`` gives the attachment frame
        # the free joint (MuJoCo only allows free joints on top-level bodies).
        body = self._mjcf_root.worldbody
        self._geom = body.add(
            "geom", name="cup_body", type="cylinder", size=[CUP_RADIUS, CUP_HEIGHT / 2],
            pos=[0, 0, CUP_HEIGHT / 2], rgba=rgba, mass=CUP_MASS, friction=[1.2, 0.01, 0.001],
            condim=4, **SOLID)
        # Dark disc on top reads as the opening; the handle faces the camera (-y).
        body.add("geom", name="cup_inside", type="cylinder", size=[CUP_RADIUS * 0.8, 0.001],
                 pos=[0, 0, CUP_HEIGHT + 0.0005], rgba=[0.05, 0.1, 0.25, 1], mass=1e-4,
                 **VISUAL)
        body.add("geom", name="cup_handle", type="capsule", size=[0.007],
                 fromto=[0, -CUP_RADIUS, CUP_HEIGHT * 0.7, 0, -CUP_RADIUS - 0.018,
                         CUP_HEIGHT * 0.45], rgba=rgba, mass=1e-3, **VISUAL)
        self._grasp_site = body.add("site", name="cup_grasp", pos=[0, 0, CUP_GRASP_HEIGHT],
                                    size=[0.005], rgba=[0, 0, 0, 0])
        self._bottom_site = body.add("site", name="cup_bottom", pos=[0, 0, 0], size=[0.005],
                                     rgba=[0, 0, 0, 0])

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root

    @property
    def joint(self) -> mjcf.Element:
        """The free joint of the attachment frame (after ``add_free_entity``)."""
        return mjcf.get_frame_freejoint(self._mjcf_root)

    @property
    def grasp_site(self) -> mjcf.Element:
        return self._grasp_site

    def set_cup_pose(self, physics, pos, quat=(1.0, 0.0, 0.0, 0.0)) -> None:
        """Place the cup bottom centre at ``pos`` (world) and zero its velocity."""
        jnt = physics.bind(self.joint)
        jnt.qpos = np.concatenate([np.asarray(pos, float), np.asarray(quat, float)])
        jnt.qvel = np.zeros(6)

    def bottom_pos(self, physics) -> np.ndarray:
        return np.array(physics.bind(self._bottom_site).xpos, dtype=np.float64)

    def quat(self, physics) -> np.ndarray:
        return np.array(physics.bind(self.joint).qpos[3:7], dtype=np.float64)

    def axis_up(self, physics) -> float:
        """z-component of the cup's axis: 1 upright, 0 on its side, -1 upside down."""
        return float(physics.bind(self._bottom_site).xmat[8])


class CoffeeMachine(composer.Entity):
    """Drip tray (the cup slot) beside a column; a head with spout overhangs the slot.

    Seen from the front camera the column stands at +x, the head reaches over the slot
    towards -x, and the green button sits on top of the head on a spring-loaded slide.
    """

    SLOT = np.array([0.0, 0.0, 0.01])  # slot centre (tray surface) in the machine frame
    BUTTON_TRAVEL = 0.015
    HEAD_TOP = 0.32

    def _build(self) -> None:
        root = mjcf.RootElement(model="coffee_machine")
        self._mjcf_root = root
        body = root.worldbody.add("body", name="machine")
        self._body = body
        grey = [0.22, 0.22, 0.25, 1]
        black = [0.05, 0.05, 0.05, 1]
        body.add("geom", name="tray", type="box", size=[0.06, 0.065, 0.005], pos=[0, 0, 0.005],
                 rgba=black, **SOLID)
        # low rim around the tray so the slot reads as a slot
        for i, (px, sx) in enumerate([(-0.058, 0.004), (0.058, 0.004)]):
            body.add("geom", name=f"rim{i}", type="box", size=[sx, 0.065, 0.006],
                     pos=[px, 0, 0.012], rgba=[0.35, 0.35, 0.38, 1], **SOLID)
        body.add("geom", name="column", type="box", size=[0.04, 0.07, 0.16],
                 pos=[0.105, 0, 0.16], rgba=grey, **SOLID)
        body.add("geom", name="head", type="box", size=[0.06, 0.07, 0.03],
                 pos=[0.085, 0, self.HEAD_TOP - 0.03], rgba=grey, **SOLID)
        body.add("geom", name="spout", type="cylinder", size=[0.012, 0.015],
                 pos=[0.04, 0, self.HEAD_TOP - 0.075], rgba=black, **VISUAL)
        button = body.add("body", name="button", pos=[0.095, 0, self.HEAD_TOP])
        self._button_joint = button.add(
            "joint", name="button_slide", type="slide", axis=[0, 0, 1],
            range=[-self.BUTTON_TRAVEL, 0], limited=True, stiffness=300, springref=0,
            damping=2.0, armature=0.01)
        self._button_geom = button.add(
            "geom", name="button_cap", type="cylinder", size=[0.025, 0.01], pos=[0, 0, 0.01],
            rgba=[0.1, 0.85, 0.2, 1], mass=0.02, **SOLID)
        self._button_site = button.add("site", name="button_top", pos=[0, 0, 0.02],
                                       size=[0.005], rgba=[0, 0, 0, 0])
        self._slot_site = body.add("site", name="slot", pos=self.SLOT.tolist(), size=[0.005],
                                   rgba=[0, 0, 0, 0])
        root.contact.add("exclude", body1=body, body2=button)

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root

    @property
    def button_joint(self) -> mjcf.Element:
        return self._button_joint

    def slot_pos(self, physics) -> np.ndarray:
        return np.array(physics.bind(self._slot_site).xpos, dtype=np.float64)

    def button_top(self, physics) -> np.ndarray:
        """World position of the button's top at rest (independent of its depression)."""
        pos = np.array(physics.bind(self._button_site).xpos, dtype=np.float64)
        pos[2] -= self.button_depression(physics)
        return pos

    def button_depression(self, physics) -> float:
        """How far (m, >= 0) the button is pushed in."""
        return float(-physics.bind(self._button_joint).qpos[0])


class DrawerCabinet(composer.Entity):
    """A box cabinet with a drawer opening towards the camera (-y) and a flat top.

    The drawer rides a slide joint (qpos = opening in metres). Its handle is a vertical bar
    in front of the drawer face, so a gripper whose fingers close along x can grasp it
    from above. The cup can start inside the drawer; the top is a place surface.
    """

    HALF_X = 0.11
    HALF_Y = 0.10
    TOP_Z = 0.14  # leaves 3 cm over the cup so it cannot wedge under the top
    MAX_OPEN = 0.2
    DRAWER_FLOOR = 0.02  # world z of the drawer floor's top surface (cabinet frame)
    HANDLE_OFFSET = 0.04  # handle bar in front of the drawer face
    HANDLE_Z = 0.07
    HANDLE_HALF_LENGTH = 0.026  # the vertical bar's half length
    METAL = (0.8, 0.8, 0.85, 1.0)

    def _build(self, handle_rgba: Sequence[float] = METAL) -> None:
        root = mjcf.RootElement(model="drawer_cabinet")
        self._mjcf_root = root
        hx, hy, top = self.HALF_X, self.HALF_Y, self.TOP_Z
        wood = [0.5, 0.3, 0.15, 1]
        body = root.worldbody.add("body", name="cabinet")
        self._body = body
        body.add("geom", name="bottom", type="box", size=[hx, hy, 0.005], pos=[0, 0, 0.005],
                 rgba=wood, **SOLID)
        for side in (-1, 1):
            body.add("geom", name=f"wall{side + 1}", type="box", size=[0.005, hy, top / 2],
                     pos=[side * (hx - 0.005), 0, top / 2], rgba=wood, **SOLID)
        body.add("geom", name="back", type="box", size=[hx, 0.005, top / 2],
                 pos=[0, hy - 0.005, top / 2], rgba=wood, **SOLID)
        body.add("geom", name="top", type="box", size=[hx, hy, 0.005], pos=[0, 0, top - 0.005],
                 rgba=[0.6, 0.38, 0.2, 1], **SOLID)
        self._top_site = body.add("site", name="top_centre", pos=[0, 0, top], size=[0.005],
                                  rgba=[0, 0, 0, 0])
        drawer = body.add("body", name="drawer", pos=[0, 0, 0])
        self._drawer_body = drawer
        self._slide = drawer.add("joint", name="drawer_slide", type="slide", axis=[0, -1, 0],
                                 range=[0, self.MAX_OPEN], limited=True, damping=6.0,
                                 frictionloss=0.2, armature=0.05)
        light = [0.85, 0.65, 0.4, 1]
        ix, iy = hx - 0.013, hy - 0.012
        floor = self.DRAWER_FLOOR
        drawer.add("geom", name="d_floor", type="box", size=[ix, iy, 0.004],
                   pos=[0, 0, floor - 0.004], rgba=light, mass=0.2, **SOLID)
        wall_h = 0.025
        for side in (-1, 1):
            drawer.add("geom", name=f"d_wall{side + 1}", type="box", size=[0.004, iy, wall_h],
                       pos=[side * (ix - 0.004), 0, floor + wall_h], rgba=light, mass=0.05,
                       **SOLID)
        drawer.add("geom", name="d_back", type="box", size=[ix, 0.004, wall_h],
                   pos=[0, iy - 0.004, floor + wall_h], rgba=light, mass=0.05, **SOLID)
        face_y = -hy + 0.006
        face_half = (top - 0.013 - 0.013) / 2
        drawer.add("geom", name="d_face", type="box", size=[hx - 0.012, 0.006, face_half],
                   pos=[0, face_y, 0.013 + face_half], rgba=light, mass=0.1, **SOLID)
        metal = list(self.METAL)  # the posts stay metal whatever colour the bar is
        hy_bar = face_y - 0.006 - self.HANDLE_OFFSET
        self._handle = drawer.add(
            "geom", name="handle_bar", type="cylinder",
            size=[HANDLE_RADIUS, self.HANDLE_HALF_LENGTH],
            pos=[0, hy_bar, self.HANDLE_Z], rgba=list(handle_rgba), mass=0.02,
            friction=[1.5, 0.01, 0.001], condim=4, **SOLID)
        for i, z in enumerate((self.HANDLE_Z - 0.02, self.HANDLE_Z + 0.02)):
            drawer.add("geom", name=f"handle_post{i}", type="capsule", size=[0.005],
                       fromto=[0, hy_bar, z, 0, face_y - 0.006, z], rgba=metal, mass=0.005,
                       **VISUAL)
        self._handle_site = drawer.add("site", name="handle", pos=[0, hy_bar, self.HANDLE_Z],
                                       size=[0.005], rgba=[0, 0, 0, 0])
        self._inside_site = drawer.add("site", name="inside", pos=[0, 0.0, floor],
                                       size=[0.005], rgba=[0, 0, 0, 0])
        root.contact.add("exclude", body1=body, body2=drawer)

    @property
    def mjcf_model(self) -> mjcf.RootElement:
        return self._mjcf_root

    @property
    def slide(self) -> mjcf.Element:
        return self._slide

    def drawer_open(self, physics) -> float:
        return float(physics.bind(self._slide).qpos[0])

    def set_drawer_open(self, physics, value: float) -> None:
        jnt = physics.bind(self._slide)
        jnt.qpos = [float(np.clip(value, 0.0, self.MAX_OPEN))]
        jnt.qvel = [0.0]

    def handle_pos(self, physics) -> np.ndarray:
        return np.array(physics.bind(self._handle_site).xpos, dtype=np.float64)

    def inside_pos(self, physics) -> np.ndarray:
        """World position of the drawer floor centre (moves with the drawer)."""
        return np.array(physics.bind(self._inside_site).xpos, dtype=np.float64)

    def top_pos(self, physics) -> np.ndarray:
        return np.array(physics.bind(self._top_site).xpos, dtype=np.float64)

    def front_y(self, physics) -> float:
        """World y of the cabinet's front plane (drawer face when closed)."""
        return float(physics.bind(self._body).xpos[1] - self.HALF_Y)


def cup_outline(physics) -> np.ndarray:
    """Points on the top and bottom rims of the cup's body cylinder (world, m): what the
    camera framing checks project to see how large the cup is in the image."""
    gid = physics.model.name2id("cup/cup_body", "geom")
    radius, half = physics.model.geom_size[gid, :2]
    angle = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    rim = np.stack([radius * np.cos(angle), radius * np.sin(angle), np.zeros_like(angle)], 1)
    local = np.concatenate([rim + [0, 0, -half], rim + [0, 0, half]])
    return physics.data.geom_xpos[gid] + local @ physics.data.geom_xmat[gid].reshape(3, 3).T
