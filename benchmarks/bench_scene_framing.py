"""How large the cup and the arms are at 64x64, and whether the predicate objects are in view.

Run: .venv/bin/python benchmarks/bench_scene_framing.py [--seeds 20] [--demos 3]
     [--figure docs/img/scene_framing.png] [--before OLD_GRID.png]

Prints, per task:
* the cup's projected width in pixels (camera projection of its body's rims) over the reset
  states of every setting, and its rendered footprint (pixel count and width in a
  segmentation render) in robot frames with the cup on the table (coffee ``default``,
  cup_retrieval ``drawer_open_cup_on_table``);
* the closest any predicate object (cup rims, end effector and finger/hand geoms, button
  and slot, drawer handle and cabinet top) comes to the image edge, over the resets of
  every setting for both embodiments and along the demos below (negative: cut off);
* the arm's pixel area, robot vs human, for the same end-effector positions: along scripted
  human demos, with the robot put where the hand is (``apply_robot_state``).

``--figure`` writes the scene grid (rows: coffee, cup_retrieval; columns: robot default,
robot cup_in_gripper, human default, human cup_in_gripper; reset states of seed 1, 4x
nearest-neighbour); with ``--before`` a grid of the same layout is stacked above it.
"""

from __future__ import annotations

import argparse
import sys

import mujoco
import numpy as np

import avid_rl  # noqa: F401  (MUJOCO_GL, torch before dm_control)
from avid_rl.sim import make_composer_env, settings_for
from avid_rl.sim.arena import project_points
from avid_rl.sim.embodiments import HAND_GEOMS
from avid_rl.sim.paired import apply_robot_state, robot_state_from_human
from avid_rl.sim.props import cup_outline
from avid_rl.sim.scripted import ScriptedController

ARM_PREFIX = {"robot": "sawyer/", "human": "human/"}
VISIBLE_CUP = {"coffee": "default", "cup_retrieval": "drawer_open_cup_on_table"}  # cup on table



def predicate_points(env, embodiment: str) -> np.ndarray:
    """World points of what the stage predicates name: cup, hand, button/slot or handle/top."""
    physics, task = env.physics, env.task
    hand = [physics.data.geom_xpos[physics.model.name2id(n, "geom")]
            for n in HAND_GEOMS[embodiment]]
    points = [cup_outline(physics), task.embodiment.ee_pos(physics)[None], np.stack(hand)]
    if task.machine is not None:
        points += [task.machine.button_top(physics)[None], task.machine.slot_pos(physics)[None]]
    if task.cabinet is not None:
        points += [task.cabinet.handle_pos(physics)[None], task.cabinet.top_pos(physics)[None]]
    return np.concatenate(points)


class Segmenter:
    """Geom-id image of an env's camera (one kept segmentation renderer)."""

    def __init__(self, env, size: int) -> None:
        self._renderer = mujoco.Renderer(env.physics.model.ptr, size, size)
        self._renderer.enable_segmentation_rendering()
        self._camera = int(env.physics.bind(env.task.root_entity.camera).element_id)

    def geom_ids(self, physics) -> np.ndarray:
        self._renderer.update_scene(physics.data.ptr, camera=self._camera)
        seg = self._renderer.render()
        return np.where(seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, seg[..., 0], -1)

    def close(self) -> None:
        self._renderer.close()


def geoms_with_prefix(physics, prefix: str) -> np.ndarray:
    names = [physics.model.id2name(g, "geom") or "" for g in range(physics.model.ngeom)]
    return np.array([g for g, n in enumerate(names) if n.startswith(prefix)])


def framing_stats(task: str, seeds: int, size: int) -> dict:
    widths, margins = [], []
    for embodiment in ("robot", "human"):
        for setting in settings_for(task):
            env = make_composer_env(task, embodiment, setting=setting, image_size=size,
                                    random_state=0)
            camera = env.task.root_entity.camera
            for seed in range(seeds):
                env._random_state = np.random.RandomState(seed)
                env.reset()
                uv = project_points(env.physics, camera, predicate_points(env, embodiment), size)
                margins.append(min(uv.min(), size - uv.max()))
                if embodiment == "robot":
                    u = project_points(env.physics, camera, cup_outline(env.physics), size)[:, 0]
                    widths.append(u.max() - u.min())
    env = make_composer_env(task, "robot", setting=VISIBLE_CUP[task], image_size=size,
                            random_state=0)
    seg = Segmenter(env, size)
    cup_ids = geoms_with_prefix(env.physics, "cup/")
    counts, seg_widths = [], []
    for seed in range(seeds):
        env._random_state = np.random.RandomState(seed)
        env.reset()
        mask = np.isin(seg.geom_ids(env.physics), cup_ids)
        counts.append(mask.sum())
        cols = np.flatnonzero(mask.any(axis=0))
        seg_widths.append(cols.max() - cols.min() + 1 if cols.size else 0)
    seg.close()
    return {"width": np.array(widths), "margin": float(np.min(margins)),
            "cup_pixels": np.array(counts), "cup_seg_width": np.array(seg_widths)}


def demo_stats(task: str, demos: int, size: int, every: int = 5) -> dict:
    """Arm areas and predicate-object edge margins along human demos and their robot pairs."""
    human = make_composer_env(task, "human", image_size=size, random_state=0)
    robot = make_composer_env(task, "robot", image_size=size, random_state=0)
    segs = {"human": Segmenter(human, size), "robot": Segmenter(robot, size)}
    ids = {"human": geoms_with_prefix(human.physics, ARM_PREFIX["human"]),
           "robot": geoms_with_prefix(robot.physics, ARM_PREFIX["robot"])}
    areas = {"human": [], "robot": []}
    margins = []
    for seed in range(demos):
        human._random_state = np.random.RandomState(seed)
        robot._random_state = np.random.RandomState(seed)
        robot.reset()
        ts = human.reset()
        controller = ScriptedController(task, "human", rng=seed)
        controller.reset(human)
        for step in range(150):
            if step % every == 0:
                apply_robot_state(robot, robot_state_from_human(human.task, human.physics))
                for name, env in (("human", human), ("robot", robot)):
                    areas[name].append(np.isin(segs[name].geom_ids(env.physics),
                                               ids[name]).sum())
                    uv = project_points(env.physics, env.task.root_entity.camera,
                                        predicate_points(env, name), size)
                    margins.append(min(uv.min(), size - uv.max()))
            if controller.done:
                break
            ts = human.step(controller.act(ts))
    for seg in segs.values():
        seg.close()
    return {"robot": np.array(areas["robot"]), "human": np.array(areas["human"]),
            "margin": float(np.min(margins))}


def scene_grid(size: int) -> np.ndarray:
    rows = []
    for task in ("coffee", "cup_retrieval"):
        row = []
        for embodiment in ("robot", "human"):
            for setting in ("default", "cup_in_gripper"):
                env = make_composer_env(task, embodiment, setting=setting, image_size=size,
                                        random_state=np.random.RandomState(1))
                row.append(env.reset().observation["pixels"])
        rows.append(np.concatenate(row, 1))
    return np.concatenate(rows, 0).repeat(4, 0).repeat(4, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=20, help="resets per setting")
    parser.add_argument("--demos", type=int, default=3, help="human demos per task (areas)")
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--figure", default=None, help="write the scene grid PNG here")
    parser.add_argument("--before", default=None,
                        help="PNG of the same grid from an older build, stacked above")
    args = parser.parse_args()
    print("command:", " ".join([".venv/bin/python", *sys.argv]))
    for task in VISIBLE_CUP:  # reach is the coffee scene: nothing of its own to frame
        stats = framing_stats(task, args.seeds, args.image_size)
        w = stats["width"]
        print(f"{task:14s} cup projected width px: min {w.min():.2f}, median "
              f"{np.median(w):.2f}, max {w.max():.2f} (robot resets, every setting)")
        print(f"{task:14s} cup rendered in robot {VISIBLE_CUP[task]} frames: "
              f"{np.median(stats['cup_pixels']):.0f} px area, "
              f"{np.median(stats['cup_seg_width']):.0f} px wide (medians)")
        demo = demo_stats(task, args.demos, args.image_size)
        robot_px, human_px = demo["robot"], demo["human"]
        ratio = human_px / np.maximum(robot_px, 1)
        print(f"{task:14s} predicate objects: closest to the image edge {stats['margin']:.2f} "
              f"px at resets, {demo['margin']:.2f} px along demos (negative = cut off)")
        print(f"{task:14s} arm area px, same end-effector positions ({len(robot_px)} frames): "
              f"robot {robot_px.mean():.0f}, human {human_px.mean():.0f}, human/robot "
              f"{human_px.mean() / robot_px.mean():.2f} (per-frame median "
              f"{np.median(ratio):.2f})")
    if args.figure:
        import imageio.v3 as iio

        grid = scene_grid(args.image_size)
        if args.before:
            before = iio.imread(args.before)[..., :3]
            if before.shape != grid.shape:
                raise ValueError(f"--before is {before.shape}, the grid is {grid.shape}")
            gap = np.full((8, grid.shape[1], 3), 255, np.uint8)
            grid = np.concatenate([before, gap, grid], 0)
        iio.imwrite(args.figure, grid)
        print("figure:", args.figure)


if __name__ == "__main__":
    main()
