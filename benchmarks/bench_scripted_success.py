"""Scripted-demo success rates (all stages) per task x embodiment, plus random actions.

Run: .venv/bin/python benchmarks/bench_scripted_success.py [--episodes 50] [--max-speed 0.6]
     [--control-timestep 0.05] [--tasks coffee cup_retrieval] [--first-seed 0]
     [--sim KEY=VALUE ..]  (task keyword arguments, e.g. handle_grasp=between for
     cup_retrieval: the same as the main job's task.sim.KEY=VALUE)
Each episode uses a fresh seed (env random_state and controller rng = seed). Also prints
how often uniformly random robot actions reach stage 1 within the same step budget.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from omegaconf import OmegaConf
from tqdm import tqdm

import avid_rl  # noqa: F401  (MUJOCO_GL, import order)
from avid_rl.sim import TASK_NAMES, make_composer_env
from avid_rl.sim.scripted import ScriptedController, run_demo


def sim_kwargs(parser: argparse.ArgumentParser, pairs: list[str]) -> dict:
    """``KEY=VALUE`` strings as task keyword arguments, values parsed as a config override's
    are (numbers, booleans, lists, text)."""
    bad = [pair for pair in pairs if pair.partition("=")[1] != "=" or pair.startswith("=")]
    if bad:
        parser.error(f"--sim takes KEY=VALUE, got {bad[0]!r}")
    return OmegaConf.to_container(OmegaConf.from_dotlist(pairs))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--max-steps", type=int, default=150)
    parser.add_argument("--max-speed", type=float, default=0.6)
    parser.add_argument("--noise", type=float, default=0.1)
    parser.add_argument("--control-timestep", type=float, default=0.05,
                        help="seconds per action (the main job's env.control_timestep)")
    parser.add_argument("--tasks", nargs="+", default=list(TASK_NAMES), choices=TASK_NAMES)
    parser.add_argument("--first-seed", type=int, default=0,
                        help="episodes use seeds first-seed, first-seed + 1, ...")
    parser.add_argument("--sim", nargs="*", default=[], metavar="KEY=VALUE",
                        help="task keyword arguments (numbers are parsed; the rest stay text)")
    parser.add_argument("--figure", default=None,
                        help="write a PNG strip of each combination's seed-0 demo here")
    args = parser.parse_args()
    env_kwargs = {"random_state": 0, "max_speed": args.max_speed,
                  "control_timestep": args.control_timestep, **sim_kwargs(parser, args.sim)}
    strips = []
    print("command:", " ".join([".venv/bin/python", *sys.argv]))
    for task in args.tasks:
        for embodiment in ("robot", "human"):
            env = make_composer_env(task, embodiment, **env_kwargs)
            successes, lengths, stage_counts = 0, [], np.zeros(env.task.num_stages)
            start = time.perf_counter()
            seeds = range(args.first_seed, args.first_seed + args.episodes)
            for seed in tqdm(seeds, desc=f"{task}/{embodiment}", leave=False):
                env._random_state = np.random.RandomState(seed)  # fresh seed, same build
                ctrl = ScriptedController(task, embodiment, rng=seed, noise=args.noise)
                steps, actions, stages = run_demo(env, ctrl, args.max_steps)
                if seed == args.first_seed and args.figure:
                    frames = [ts.observation["pixels"] for ts in steps]
                    picks = np.linspace(0, len(frames) - 1, 12).round().astype(int)
                    strips.append(np.concatenate([frames[i] for i in picks], axis=1))
                final = int(stages[-1])
                stage_counts[:final] += 1
                if final == env.task.num_stages:
                    successes += 1
                    lengths.append(len(actions))
            elapsed = time.perf_counter() - start
            rate = successes / args.episodes
            per_stage = ", ".join(f"{c / args.episodes:.2f}" for c in stage_counts)
            mean_len = np.mean(lengths) if lengths else float("nan")
            print(f"{task:14s} {embodiment:6s} all-stage success {rate:.2f} "
                  f"({successes}/{args.episodes}); per-stage cumulative [{per_stage}]; "
                  f"mean demo length {mean_len:.1f} steps; {elapsed:.1f} s")
        env = make_composer_env(task, "robot", **env_kwargs)
        rng = np.random.RandomState(12345)
        reached = 0
        for seed in range(args.episodes):
            env._random_state = np.random.RandomState(10_000 + seed)
            env.reset()
            for _ in range(args.max_steps):
                env.step(rng.uniform(-1, 1, 4).astype(np.float32))
                if env.task.stage >= 1:
                    reached += 1
                    break
        print(f"{task:14s} random robot actions: stage-1 rate {reached / args.episodes:.2f} "
              f"({reached}/{args.episodes}, {args.max_steps} steps each)")
    if args.figure:
        import imageio.v2 as imageio

        grid = np.concatenate(strips, axis=0)
        imageio.imwrite(args.figure, np.kron(grid, np.ones((2, 2, 1), np.uint8)))
        print("demo strips (rows: coffee robot/human, cup_retrieval robot/human):", args.figure)


if __name__ == "__main__":
    main()
