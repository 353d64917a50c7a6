"""Composer env step + render time (ms per control step) for each task x embodiment.

Run: PYTHONPATH=. .venv/bin/python benchmarks/bench_env.py [--steps 300] [--image-size 64]
Random actions in [-1, 1]^4; one env, one thread; the figure includes physics substeps,
task hooks and the one 64x64 render per control step (shadows off), not resets.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time

import numpy as np

import avid_rl  # noqa: F401  (MUJOCO_GL, import order)
from avid_rl.sim import TASK_NAMES, make_composer_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print("command:", " ".join(["PYTHONPATH=. .venv/bin/python", *sys.argv]))
    for task in TASK_NAMES:
        for embodiment in ("robot", "human"):
            env = make_composer_env(task, embodiment, image_size=args.image_size,
                                    random_state=0)
            rng = np.random.RandomState(0)
            best, best_cpu = np.inf, np.inf
            for _ in range(args.repeats):
                env.reset()
                actions = rng.uniform(-1, 1, (args.steps, 4)).astype(np.float32)
                start, cpu = time.perf_counter(), time.process_time()
                for action in actions:
                    env.step(action)
                best = min(best, (time.perf_counter() - start) / args.steps * 1e3)
                best_cpu = min(best_cpu, (time.process_time() - cpu) / args.steps * 1e3)
            start = time.perf_counter()
            for _ in range(10):
                env.reset()
            reset_ms = (time.perf_counter() - start) / 10 * 1e3
            print(f"{task:14s} {embodiment:6s} step+render {best:6.2f} ms/step wall, "
                  f"{best_cpu:6.2f} ms/step CPU (best of {args.repeats} x {args.steps}); "
                  f"reset {reset_ms:6.1f} ms")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (wall figures "
          "inflate when other jobs share the cores; CPU time counts this process's threads)")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory {peak:.0f} MiB")


if __name__ == "__main__":
    main()
