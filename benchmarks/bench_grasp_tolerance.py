"""How far from the cup can the robot close its fingers and still pick the cup up (coffee)?

The ladder's rung 2 never picks the cup up, so this asks whether the physics leaves the
planner a fair target: the open gripper starts at a grid of offsets from the standing
cup's grasp point (x along the fingers' travel, y across the pads, z along the cup), then
one of six action scripts runs and the stage-1 predicate ("cup picked up": held, bottom
4 cm up) is checked at every step:

- ``close_then_lift``: close for 4 steps, then full-speed up for 6;
- ``close_and_lift``: close and go up at once, for 8 steps (a planner that does not wait);
- ``lift_sideways``: close for 4 steps, then up while moving 0.7 of full speed in x and y;
- ``descend_close_lift``: start with the pads 2 cm over the cup's rim (``--dz`` is ignored),
  come straight down to the grasp height in 4 steps, then ``close_then_lift``: the descent
  rung 2 fails in, with the offset the latent misreads (about 2 cm per axis);
- ``push_full`` / ``push_half``: start 12 cm to the cup's -x side (plus the grid's dx), the
  open fingers at the grasp height + ``--dz``, and move +x at full / half speed for 6
  steps: does a sideways push knock the cup over, or slide it? ``push_y_full``: the same
  from 12 cm to the -y side along +y, across the pads.

Cells: ``#`` picked up, ``X`` the cup toppled (unrecoverable), ``t`` tilted past 15 degrees,
``.`` neither. ``--finger-open`` / ``--finger-width`` probe another gripper (the tasks'
``finger_open`` / ``finger_width``), ``--table-friction`` a smoother table (the tasks'
``table_friction``). It reads and sets the simulator's state (a property of the lab, not
of AVID). Run:

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_grasp_tolerance.py
    ... --scripts descend_close_lift --offsets -0.05 -0.04 -0.03 -0.02 0 0.02 0.03 0.04 0.05 \
        [--finger-open 0.065] [--finger-width 0.05]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import torch

import avid_rl  # noqa: F401  (torch before dm_control)
from avid_rl.envs import AvidEnv
from avid_rl.sim.props import CUP_GRASP_HEIGHT, CUP_HEIGHT, CUP_RADIUS
from avid_rl.sim.sawyer import FINGER_OPEN, FINGER_WIDTH, PAD_BELOW_TCP
from avid_rl.sim.tasks import UPRIGHT_COS, coffee

_CLOSE_THEN_LIFT = [(0, 0, 0, 1)] * 4 + [(0, 0, 1, 1)] * 6
SCRIPTS = {
    "close_then_lift": _CLOSE_THEN_LIFT,
    "close_and_lift": [(0, 0, 1, 1)] * 8,
    "lift_sideways": [(0, 0, 0, 1)] * 4 + [(0.7, 0.7, 1, 1)] * 6,
    # 7.2 cm down at 3 cm a step (max_speed x control step), then a step to settle
    "descend_close_lift": ([(0, 0, -1, -1)] * 2 + [(0, 0, -0.4, -1), (0, 0, 0, -1)]
                           + _CLOSE_THEN_LIFT),
    # open fingers pushed along x through the cup's place: 18 cm at full speed, 9 at half
    "push_full": [(1, 0, 0, -1)] * 6,
    "push_half": [(0.5, 0, 0, -1)] * 6,
    # the same across the pads: the fingers' sides sweep along y through the cup's place
    "push_y_full": [(0, 1, 0, -1)] * 6,
}
# where a script starts, above the grasp height (m); the others start at each --dz
START_DZ = {"descend_close_lift": CUP_HEIGHT + PAD_BELOW_TCP + 0.02 - CUP_GRASP_HEIGHT}
# where a script starts along x, added to the grid's dx (m): the pushes start with the
# leading finger 7 cm from the cup's axis, clear of it
START_DX = {"push_full": -0.12, "push_half": -0.12}
START_DY = {"push_y_full": -0.12}


def grid(env: AvidEnv, offset: list[float], script: str, offsets: list[float],
         dz: float) -> np.ndarray:
    """Per (dy, dx) offset of the tcp from the cup's grasp point: '#' picked up, 'X' toppled,
    't' tilted, '.' neither."""
    task, physics = env.composer_env.task, env.composer_env.physics
    out = np.full((len(offsets), len(offsets)), ".", dtype="<U1")
    for i, dy in enumerate(offsets):
        for j, dx in enumerate(offsets):
            offset[:] = [START_DX.get(script, 0.0) + dx, START_DY.get(script, 0.0) + dy, dz]
            td = env.reset()
            picked = False
            for action in SCRIPTS[script]:
                td["action"] = torch.tensor(action, dtype=torch.float32)
                td = env.step(td)["next"]
                picked |= bool(td["state", "predicates"][0])
            if picked:
                out[i, j] = "#"
            elif env.unrecoverable():
                out[i, j] = "X"
            elif task.cup.axis_up(physics) < UPRIGHT_COS:
                out[i, j] = "t"
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--offsets", type=float, nargs="+",
                        default=[-0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03],
                        help="x and y offsets of the tcp from the cup's axis (m)")
    parser.add_argument("--dz", type=float, nargs="+", default=[-0.02, 0.0, 0.02, 0.03, 0.04],
                        help="offsets from the grasp height (m)")
    parser.add_argument("--scripts", nargs="+", default=list(SCRIPTS), choices=list(SCRIPTS))
    parser.add_argument("--finger-open", type=float, default=FINGER_OPEN,
                        help="the open fingers' inner faces from the centre line (m)")
    parser.add_argument("--finger-width", type=float, default=FINGER_WIDTH,
                        help="each pad's width across the grip (m)")
    parser.add_argument("--table-friction", type=float, default=None,
                        help="the table's sliding friction (the task's table_friction; "
                             "unset: the cup's 1.2 sets the cup on the table)")
    args = parser.parse_args()
    print("command:", " ".join([".venv/bin/python", *sys.argv]))
    print(f"cup radius {CUP_RADIUS * 100:.1f} cm, finger opening {args.finger_open * 100:.1f} "
          f"cm, pad width {args.finger_width * 100:.1f} cm, grasp height "
          f"{CUP_GRASP_HEIGHT * 100:.1f} cm, table friction {args.table_friction or 'unset'}")
    # The gripper_around_cup setting puts the open fingers around the standing cup; here at
    # exactly the requested offset instead of a random one.
    offset = [0.0, 0.0, 0.0]
    coffee.CoffeeTask._around_cup_start = staticmethod(
        lambda xy, _rs: np.array([xy[0] + offset[0], xy[1] + offset[1],
                                  CUP_GRASP_HEIGHT + offset[2]]))
    env = AvidEnv("coffee", "robot", setting="gripper_around_cup", seed=0,
                  task_kwargs={"finger_open": args.finger_open,
                               "finger_width": args.finger_width,
                               "table_friction": args.table_friction})
    t0 = time.monotonic()
    cols = " ".join(f"{o * 100:+5.1f}" for o in args.offsets)
    for script in args.scripts:
        for dz in [START_DZ[script]] if script in START_DZ else args.dz:
            cells = grid(env, offset, script, args.offsets, dz)
            counts = {c: int((cells == c).sum()) for c in "#Xt"}
            print(f"\n{script}, dz {dz * 100:+.1f} cm: picked up in {counts['#']} / {cells.size}, "
                  f"toppled {counts['X']}, tilted {counts['t']} (rows dy, columns dx, cm)\n"
                  f"   dy\\dx {cols}")
            for dy, row in zip(args.offsets, cells, strict=True):
                print(f"  {dy * 100:+5.1f} " + " ".join(f"    {c}" for c in row))
    print(f"\n{time.monotonic() - t0:.0f} s")


if __name__ == "__main__":
    main()
