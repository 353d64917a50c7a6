"""What the random robot data shows of each stage, per setting: does it hold the transitions?

The world model learns the dynamics only from what its data shows. An episode that *starts*
at a stage (the person put the cup in the gripper) shows the stage, not how to reach it;
only an episode whose stage goes up shows the transition (for coffee's stage 1: fingers
closing on the standing cup, then lifting it). This counts both, per setting of the
random robot data (the main job's cached collect phase for the overrides; collected if
missing). The stage labels are the simulator's: a diagnostic, never AVID's reward.

Rerun (figures in docs/diagnose.md):

    PYTHONPATH=. .venv/bin/python benchmarks/bench_random_data.py
    PYTHONPATH=. .venv/bin/python benchmarks/bench_random_data.py -- \
        'data.robot_random.settings=[default,cup_in_gripper,cup_in_machine,cup_near_machine,gripper_around_cup]'
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import avid_rl  # noqa: F401  (torch before dm_control)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    args = parser.parse_args()

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir, keys
    from avid_rl.data.storage import episode_bounds, load_frames
    from avid_rl.runs.phases import collect_phase

    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=["preset=quick", *args.overrides])
    _, data = collect_phase(cfg)
    frames, meta = load_frames(data["robot_random"]["path"])
    segments = meta["settings"]  # the setting of each of the n + 1 segments
    bounds = episode_bounds(frames.get(keys.EPISODE))
    per_segment = max(1, -(-len(bounds) // len(segments)))  # as collect._collect splits them
    stage = frames.get(keys.STAGE)
    rows: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for e, (a, b) in enumerate(bounds):
        row = rows[segments[min(e // per_segment, len(segments) - 1)]]
        s = stage[a:b]
        row["episodes"] += 1
        row["frames"] += b - a
        row["start_at_1+"] += int(s[0] >= 1)
        for i in range(1, int(cfg.task.num_stages) + 1):
            row[f"to_{i}"] += int(s[0] < i <= int(s.max()))
            row[f"frames_at_{i}+"] += int((s >= i).sum())
    stages = range(1, int(cfg.task.num_stages) + 1)
    head = ["setting", "episodes", "frames", "start at stage ≥ 1",
            *[f"reach stage {i} (from below)" for i in stages]]
    print(f"random robot data, {cfg.task.name}: {len(bounds)} episodes, {stage.shape[0]} frames, "
          f"segments {segments}")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    total: dict[str, int] = defaultdict(int)
    for name, row in rows.items():
        for k, v in row.items():
            total[k] += v
        print(f"| {name} | {row['episodes']} | {row['frames']} | {row['start_at_1+']} | "
              + " | ".join(str(row[f"to_{i}"]) for i in stages) + " |")
    print(f"| all | {total['episodes']} | {total['frames']} | {total['start_at_1+']} | "
          + " | ".join(str(total[f"to_{i}"]) for i in stages) + " |")
    out = Path("outputs/bench")
    out.mkdir(parents=True, exist_ok=True)
    (out / "random_data.json").write_text(json.dumps(
        {"overrides": args.overrides, "segments": segments,
         "per_setting": {k: dict(v) for k, v in rows.items()}}, indent=1))
    print("wrote outputs/bench/random_data.json. Rerun: PYTHONPATH=. .venv/bin/python "
          "benchmarks/bench_random_data.py [-- overrides]")


if __name__ == "__main__":
    main()
