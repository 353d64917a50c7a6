"""What the random robot data shows of each stage, per setting: does it hold the transitions?

The world model learns the dynamics only from what its data shows. An episode that *starts*
with a stage's predicate true (the person put the cup in the gripper) shows the stage, not
how to reach it; only an episode where the predicate turns true (an onset) shows the
transition (for coffee's stage 1: fingers closing on the standing cup, then lifting it).
This counts both, per stage predicate and per setting of the random robot data (the main
job's cached collect phase for the overrides; collected if missing). The predicates are
the simulator's: a diagnostic, never AVID's reward.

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
    from avid_rl.data.collect import segment_of
    from avid_rl.data.storage import episode_bounds, load_frames
    from avid_rl.runs.phases import collect_phase

    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=["preset=quick", *args.overrides])
    _, data = collect_phase(cfg)
    frames, meta = load_frames(data["robot_random"]["path"])
    segments = meta["settings"]  # the setting of each of the n + 1 segments
    bounds = episode_bounds(frames.get(keys.EPISODE))
    predicates = frames.get(keys.STATE).get("predicates").bool()  # [N, S], per frame
    stages = range(1, predicates.shape[1] + 1)
    rows: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for e, (a, b) in enumerate(bounds):
        row = rows[segments[segment_of(e, len(bounds), len(segments))]]
        p = predicates[a:b]
        row["episodes"] += 1
        row["frames"] += b - a
        for i in stages:
            held = p[:, i - 1]
            row[f"start_{i}"] += int(held[0])
            # an onset: the predicate turns true after a frame where it was false
            row[f"onset_{i}"] += int(bool((~held[:-1] & held[1:]).any()))
            row[f"frames_{i}"] += int(held.sum())
    head = ["setting", "episodes", *[f"stage {i}: start / onset / frames" for i in stages]]
    print(f"random robot data, {cfg.task.name}: {len(bounds)} episodes, "
          f"{predicates.shape[0]} frames, segments {segments}")
    print("(per stage predicate: episodes where it holds at the start / episodes where it "
          "turns true / frames where it holds)")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    total: dict[str, int] = defaultdict(int)

    def cells(row: dict[str, int]) -> str:
        return " | ".join(f"{row[f'start_{i}']} / {row[f'onset_{i}']} / {row[f'frames_{i}']}"
                          for i in stages)

    for name, row in rows.items():
        for k, v in row.items():
            total[k] += v
        print(f"| {name} | {row['episodes']} | {cells(row)} |")
    print(f"| all | {total['episodes']} | {cells(total)} |")
    out = Path("outputs/bench")
    out.mkdir(parents=True, exist_ok=True)
    (out / "random_data.json").write_text(json.dumps(
        {"overrides": args.overrides, "segments": segments,
         "per_setting": {k: dict(v) for k, v in rows.items()}}, indent=1))
    print("wrote outputs/bench/random_data.json. Rerun: PYTHONPATH=. .venv/bin/python "
          "benchmarks/bench_random_data.py [-- overrides]")


if __name__ == "__main__":
    main()
