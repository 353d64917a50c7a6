"""What a zoomed cup-retrieval camera keeps in view: the price of a larger handle.

A narrower lens shows the handle bar with more pixels (``bench_handle_ceiling.py`` measures
what that buys a classifier) and crops the rest of the scene. Per camera of
``bench_handle_ceiling.CAMERAS`` this prints the handle bar's projected length and
thickness (px at 64x64), the share of the random robot frames whose tcp projects inside
the image (2 px margin; the frames of a collect cache, read from their recorded state) and
the same share over whole scripted robot demos (new seeds). Projection only, no rendering: seconds.
The state is read only to place points (a diagnostic).

Run (``--random``: the random robot data of any cup-retrieval collect cache, the camera
does not change the state; without it, the main job's ``task=cup_retrieval`` collection,
collected first if it is not cached):

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_framing_coverage.py \\
        [--random outputs/cache/collect/<cup_retrieval-hash>/robot_random] [--demos 5]
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from bench_handle_ceiling import CAMERAS  # this folder is on sys.path when run as a script

import avid_rl  # noqa: F401  (MUJOCO_GL, torch before dm_control)
from avid_rl.data.storage import load_frames
from avid_rl.sim import make_composer_env
from avid_rl.sim.arena import project_points
from avid_rl.sim.props import HANDLE_RADIUS, DrawerCabinet
from avid_rl.sim.scripted import ScriptedController

SIZE, MARGIN = 64, 2.0


def in_view(physics, camera, points: np.ndarray) -> np.ndarray:
    uv = project_points(physics, camera, points, SIZE)
    return np.all((uv >= MARGIN) & (uv <= SIZE - MARGIN), axis=1)


def demo_tcp(env, seed: int, max_steps: int = 150) -> np.ndarray:
    """The tcp along one scripted robot demo (start included)."""
    env._random_state = np.random.RandomState(seed)
    ts = env.reset()
    ctrl = ScriptedController("cup_retrieval", "robot", rng=seed, noise=0.1)
    ctrl.reset(env)
    points = [env.task.privileged_state(env.physics)["ee_pos"].copy()]
    for _ in range(max_steps):
        ts = env.step(ctrl.act(ts))
        points.append(env.task.privileged_state(env.physics)["ee_pos"].copy())
        if ctrl.done:
            break
    return np.stack(points)


def main_job_random_data() -> str:
    """The robot_random folder of ``avid-rl task=cup_retrieval``'s collect phase."""
    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir
    from avid_rl.runs.phases import collect_phase

    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=["task=cup_retrieval"])
    _, data = collect_phase(cfg)
    return data["robot_random"]["path"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--random", default=None, help="a robot_random folder of a collect "
                        "cache (cup_retrieval); default: the main job's")
    parser.add_argument("--demos", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=60000)
    parser.add_argument("--cameras", nargs="*", default=list(CAMERAS), choices=list(CAMERAS))
    args = parser.parse_args()
    print("command:", " ".join([".venv/bin/python", *sys.argv]), flush=True)
    frames, _ = load_frames(args.random or main_job_random_data())
    tcp_random = frames["state", "ee_pos"].numpy()
    out = {"random_frames": len(tcp_random)}
    for name in args.cameras:
        env = make_composer_env("cup_retrieval", "robot", random_state=0, **CAMERAS[name])
        env.reset()
        camera = env.task.root_entity.camera
        handle = env.task.privileged_state(env.physics)["handle_pos"]
        half = DrawerCabinet.HANDLE_HALF_LENGTH
        ends = handle + np.array([[0, 0, -half], [0, 0, half],  # the vertical bar's ends
                                  [-HANDLE_RADIUS, 0, 0], [HANDLE_RADIUS, 0, 0]])  # its sides
        bar = project_points(env.physics, camera, ends, SIZE)
        demos = [in_view(env.physics, camera, demo_tcp(env, args.first_seed + i))
                 for i in range(args.demos)]
        out[name] = {"handle_bar_px": [round(float(np.linalg.norm(bar[1] - bar[0])), 1),
                                       round(float(np.linalg.norm(bar[3] - bar[2])), 1)],
                     "random_tcp_in_view": round(float(in_view(env.physics, camera,
                                                               tcp_random).mean()), 3),
                     "demo_tcp_in_view": round(float(np.concatenate(demos).mean()), 3),
                     "demo_start_in_view": round(float(np.mean([d[0] for d in demos])), 2)}
        print(f"{name}: {json.dumps(out[name])}", flush=True)
        env.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
