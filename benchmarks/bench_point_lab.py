"""AVID's whole loop against the random planner on the point lab, over a few seeds.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_point_lab.py [--seeds 0 1 2] [--head mlp] \
        [--render colour|dot] [--world-model-steps 400] [--dot 4] [--check-resume]

The point lab (avid_rl.testing.point_lab) runs the real world model, classifiers, latent
CEM, Algorithm 1 and evaluator where the latent is the position; tests/test_learning.py
asserts the gap on seed 0. Prints per-stage successes, key presses and wall time.
``--check-resume`` also runs each random floor on the AVID run's world model
(``world_model_from``, as the test does) and says whether it equals the retrained floor.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import avid_rl  # noqa: F401  (torch before dm_control)
from avid_rl.testing.point_lab import run_point_lab


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--head", default="mlp", choices=["mlp", "quadratic"])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--render", default="colour", choices=["colour", "dot"],
                    help="the position as the frame's colour, or as a 4-px dot")
    ap.add_argument("--world-model-steps", type=int, default=400)
    ap.add_argument("--dot", type=int, default=4, help="--render dot: the dot's side (px)")
    ap.add_argument("--foreground-weight", type=float, default=0.0,
                    help="world_model.train.foreground_weight (0 = the paper's ELBO)")
    ap.add_argument("--skip-random", action="store_true", help="AVID rows only")
    ap.add_argument("--check-resume", action="store_true",
                    help="also run each random floor on the AVID run's world model")
    args = ap.parse_args()
    runs = [("cem", "cem")] + ([] if args.skip_random else [("random", "random")]) + (
        [("random", "resumed")] if args.check_resume and not args.skip_random else [])
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            results = {}
            for planner, name in runs:
                t0 = time.monotonic()
                results[name] = r = run_point_lab(
                    f"{tmp}/{name}{seed}", planner=planner, seed=seed, trials=args.trials,
                    head=args.head, render=args.render,
                    world_model_steps=args.world_model_steps, dot=args.dot,
                    foreground_weight=args.foreground_weight,
                    world_model_from=f"{tmp}/cem{seed}" if name == "resumed" else None)
                print(f"seed {seed} {name:7s}: stages {r.successes} / {r.trials}, key presses "
                      f"yes/no {r.key_presses[0]}/{r.key_presses[1]}, "
                      f"{time.monotonic() - t0:.1f} s", flush=True)
            if "resumed" in results:
                print(f"seed {seed}: the floor on AVID's world model "
                      f"{'equals' if results['resumed'] == results['random'] else 'DIFFERS from'}"
                      f" the retrained floor", flush=True)
    print("rerun: PYTHONPATH=. .venv/bin/python benchmarks/bench_point_lab.py --seeds",
          *args.seeds, "--head", args.head, "--render", args.render,
          "--world-model-steps", args.world_model_steps, "--dot", args.dot,
          "--foreground-weight", args.foreground_weight,
          *(["--skip-random"] if args.skip_random else []),
          *(["--check-resume"] if args.check_resume else []))


if __name__ == "__main__":
    main()
