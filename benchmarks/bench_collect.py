"""Collection throughput: images/s for each dataset kind, one env, this machine.

Rerun: MUJOCO_GL=egl .venv/bin/python benchmarks/bench_collect.py [--task coffee] [--episodes 6]
"""

from __future__ import annotations

import argparse
import resource
import tempfile

from hydra import compose, initialize_config_dir

import avid_rl  # noqa: F401  (sets MUJOCO_GL and import order)
from avid_rl import config_dir
from avid_rl.data.collect import DATASETS, collect_all


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--task", default="coffee")
    parser.add_argument("--episodes", type=int, default=6)
    args = parser.parse_args()
    n = args.episodes
    overrides = [f"task={args.task}", "preset=smoke"] + [
        f"data.{name}.episodes={n}" for name in DATASETS
    ] + ["data.robot_random.steps=30", "data.human_random.steps=30"]
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    with tempfile.TemporaryDirectory() as out:
        results = collect_all(cfg, out)
    print(f"collection throughput, task={args.task}, {n} episodes per dataset, one env:")
    for name, r in results.items():
        extra = f", demo success {r.success_rate:.0%}" if r.success_rate is not None else ""
        print(f"  {name:13s} {r.frames:5d} images  {r.images_per_s:7.1f} images/s{extra}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS {peak:.0f} MiB")
    print("rerun: MUJOCO_GL=egl .venv/bin/python benchmarks/bench_collect.py --task", args.task)


if __name__ == "__main__":
    main()
