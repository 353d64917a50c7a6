"""Latency of one SimCEM.act (MPC-CEM in the true simulator) at the quick preset's sizes.

Defaults are the quick preset's RL-loop planner: horizon 8, 300 candidates, 30 elites,
3 iterations (7200 simulated control steps = 72000 physics substeps per act). Coffee,
robot, ``default`` setting, goal stage 1; the timed calls are MPC steps of one episode.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_sim_cem.py [--calls 5] [--threads N]

Wall time inflates when other jobs share the cores: compare numbers from one run only.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import avid_rl  # noqa: F401  (MUJOCO_GL, import order)
from avid_rl.diagnostics import SimCEM
from avid_rl.envs.avid_env import AvidEnv
from avid_rl.runs.components import SimRobot


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--task", default="coffee")
    parser.add_argument("--stage", type=int, default=1)
    parser.add_argument("--calls", type=int, default=5)
    parser.add_argument("--horizon", type=int, default=8)
    parser.add_argument("--candidates", type=int, default=300)
    parser.add_argument("--elites", type=int, default=30)
    parser.add_argument("--iterations", type=int, default=3)
    parser.add_argument("--reward-on", default="all", choices=("all", "last"))
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    print("command:", " ".join(["PYTHONPATH=. .venv/bin/python", *sys.argv]))
    robot = SimRobot(AvidEnv(args.task, "robot", seed=0))
    robot.reset()
    cem = SimCEM(horizon=args.horizon, num_candidates=args.candidates,
                 num_elites=args.elites, iterations=args.iterations,
                 reward_on=args.reward_on, threads=args.threads, seed=0)
    cem.act(robot.env, args.stage)  # first call builds the thread pool and buffers
    wall, cpu = [], []
    for _ in range(args.calls):
        start, cpu0 = time.perf_counter(), time.process_time()
        action = cem.act(robot.env, args.stage)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - cpu0)
        robot.step(action)
    steps = args.horizon * args.candidates * args.iterations
    print(f"{args.task} stage {args.stage}: H={args.horizon} N={args.candidates} "
          f"K={args.elites} iters={args.iterations} reward_on={args.reward_on}")
    print(f"SimCEM.act: median {statistics.median(wall):.3f} s/call wall (min "
          f"{min(wall):.3f}, max {max(wall):.3f}, {args.calls} calls), "
          f"{statistics.median(cpu):.3f} s CPU; threads={cem.threads}; "
          f"{statistics.median(wall) / steps * 1e6:.0f} us per simulated control step")
    print(f"load average {os.getloadavg()[0]:.1f} on {len(os.sched_getaffinity(0))} usable "
          "CPUs (wall figures inflate when other jobs share the cores)")


if __name__ == "__main__":
    main()
