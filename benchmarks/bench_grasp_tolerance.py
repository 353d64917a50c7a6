"""How far from the cup can the robot close its fingers and still pick the cup up (coffee)?

The ladder's rung 2 never picks the cup up, so this asks whether the physics leaves the
planner a fair target: the open gripper starts at a grid of offsets from the standing
cup's grasp point (x, y across the cup, z along it), then one of three action scripts runs
and the stage-1 predicate ("cup picked up": held, bottom 4 cm up) is checked at every step:

- ``close_then_lift``: close for 4 steps, then full-speed up for 6;
- ``close_and_lift``: close and go up at once, for 8 steps (a planner that does not wait);
- ``lift_sideways``: close for 4 steps, then up while moving 0.7 of full speed in x and y.

It reads and sets the simulator's state (a property of the lab, not of AVID). Run:

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_grasp_tolerance.py
    ... --dz 0 0.02 0.04 --offsets -0.03 -0.02 -0.01 0 0.01 0.02 0.03
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import torch

import avid_rl  # noqa: F401  (torch before dm_control)
from avid_rl.envs import AvidEnv
from avid_rl.sim.props import CUP_GRASP_HEIGHT, CUP_RADIUS
from avid_rl.sim.sawyer import FINGER_OPEN
from avid_rl.sim.tasks import coffee

SCRIPTS = {
    "close_then_lift": [(0, 0, 0, 1)] * 4 + [(0, 0, 1, 1)] * 6,
    "close_and_lift": [(0, 0, 1, 1)] * 8,
    "lift_sideways": [(0, 0, 0, 1)] * 4 + [(0.7, 0.7, 1, 1)] * 6,
}


def grid(env: AvidEnv, offset: list[float], script: str, offsets: list[float],
         dz: float) -> np.ndarray:
    """Picked up (bool) per (dy, dx) offset of the tcp from the cup's grasp point."""
    out = np.zeros((len(offsets), len(offsets)), dtype=bool)
    for i, dy in enumerate(offsets):
        for j, dx in enumerate(offsets):
            offset[:] = [dx, dy, dz]
            td = env.reset()
            for action in SCRIPTS[script]:
                td["action"] = torch.tensor(action, dtype=torch.float32)
                td = env.step(td)["next"]
                out[i, j] |= bool(td["state", "predicates"][0])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--offsets", type=float, nargs="+",
                        default=[-0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03],
                        help="x and y offsets of the tcp from the cup's axis (m)")
    parser.add_argument("--dz", type=float, nargs="+", default=[-0.02, 0.0, 0.02, 0.03, 0.04],
                        help="offsets from the grasp height (m)")
    parser.add_argument("--scripts", nargs="+", default=list(SCRIPTS), choices=list(SCRIPTS))
    args = parser.parse_args()
    print("command:", " ".join([".venv/bin/python", *sys.argv]))
    print(f"cup radius {CUP_RADIUS * 100:.1f} cm, finger opening {FINGER_OPEN * 100:.1f} cm, "
          f"grasp height {CUP_GRASP_HEIGHT * 100:.1f} cm")
    # The gripper_around_cup setting puts the open fingers around the standing cup; here at
    # exactly the requested offset instead of a random one.
    offset = [0.0, 0.0, 0.0]
    coffee.CoffeeTask._around_cup_start = staticmethod(
        lambda xy, _rs: np.array([xy[0] + offset[0], xy[1] + offset[1],
                                  CUP_GRASP_HEIGHT + offset[2]]))
    env = AvidEnv("coffee", "robot", setting="gripper_around_cup", seed=0)
    t0 = time.monotonic()
    cols = " ".join(f"{o * 100:+5.1f}" for o in args.offsets)
    for script in args.scripts:
        for dz in args.dz:
            ok = grid(env, offset, script, args.offsets, dz)
            print(f"\n{script}, dz {dz * 100:+.1f} cm: picked up in {int(ok.sum())} / {ok.size} "
                  f"(rows dy, columns dx, cm)\n   dy\\dx {cols}")
            for dy, row in zip(args.offsets, ok, strict=True):
                print(f"  {dy * 100:+5.1f} " + " ".join("    #" if v else "    ." for v in row))
    print(f"\n{time.monotonic() - t0:.0f} s")


if __name__ == "__main__":
    main()
