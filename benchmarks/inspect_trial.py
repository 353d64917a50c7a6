"""What happened in one recorded evaluation trial: its frames as a PNG strip, and its trace.

The evaluator records the first ``algorithm.eval.videos`` trials as ``trial_XX.gif`` (or
``.mp4``) with ``trial_XX_trace.csv`` beside it (per step: the goal stage, C_goal where the
policy scored the frame, the stage reached, the simulator's predicates). This draws the
chosen steps side by side, each captioned with those numbers, and prints every step where
a predicate changed or a stage was first reached: a trial read as pictures instead of a
video. The predicates are the simulator's: they explain a trial, they never score AVID.
It needs a finished evaluation, so it is an inspection tool, not one of ``make bench``'s
``bench_*.py``. Run:

    PYTHONPATH=. .venv/bin/python benchmarks/inspect_trial.py <eval dir> 0 \\
        --steps 10 13 16 19 --out strip.png
    # no --steps: every 4th step
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avid_rl.data.video import read_video  # noqa: E402


def read_trial(eval_dir: Path, trial: int) -> tuple[np.ndarray, list[dict[str, str]]]:
    """(frames uint8 [T+1, H, W, 3]: frame 0 before the first step, the trace's rows)."""
    stem = eval_dir / f"trial_{trial:02d}"
    videos = [p for p in (stem.with_suffix(".gif"), stem.with_suffix(".mp4")) if p.is_file()]
    trace_csv = stem.parent / f"{stem.name}_trace.csv"
    if not videos or not trace_csv.is_file():
        raise FileNotFoundError(f"{eval_dir} holds no recorded trial {trial} (need "
                                f"{stem.name}.gif or .mp4 and {trace_csv.name}; only the "
                                "first algorithm.eval.videos trials are recorded)")
    frames = read_video(videos[0]).numpy()
    with trace_csv.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if len(frames) != len(rows) + 1:
        raise ValueError(f"{videos[0].name} has {len(frames)} frames but its trace "
                         f"{len(rows)} steps (expected one frame more than steps)")
    return frames, rows


def changes(rows: list[dict[str, str]]) -> list[str]:
    """One line per step where the goal, the stage reached or a predicate changed."""
    out, last = [], None
    for r in rows:
        key = (r["goal"], r["reached"], r["predicates"])
        if key != last:
            out.append(f"step {r['step']:>3}: goal {r['goal']}, reached {r['reached']}, "
                       f"predicates {r['predicates']}, C_goal {r['score']}")
        last = key
    return out


def write_strip(frames: np.ndarray, rows: list[dict[str, str]], steps: list[int],
                path: Path) -> Path:
    """The frames after ``steps`` in one row, each titled step / goal / C_goal / reached."""
    fig, axes = plt.subplots(1, len(steps), figsize=(1.6 * len(steps), 2.1), squeeze=False)
    for ax, s in zip(axes[0], steps, strict=True):
        ax.imshow(frames[s], interpolation="nearest")
        ax.set_axis_off()
        if s == 0:
            ax.set_title("start", fontsize=7)
            continue
        r = rows[s - 1]
        score = float(r["score"])
        c = "-" if np.isnan(score) else f"{score:.2f}"
        ax.set_title(f"step {s}, goal {r['goal']}\nC={c}, reached {r['reached']}\n"
                     f"{r['predicates']}", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("eval_dir", type=Path, help="an evaluation's output folder")
    ap.add_argument("trial", type=int, help="the trial's index (trial_XX)")
    ap.add_argument("--steps", type=int, nargs="+", help="steps to draw (default every 4th)")
    ap.add_argument("--out", type=Path, help="the PNG (default <eval dir>/trial_XX_strip.png)")
    args = ap.parse_args()
    frames, rows = read_trial(args.eval_dir, args.trial)
    steps = args.steps or list(range(0, len(rows) + 1, 4))
    bad = [s for s in steps if not 0 <= s <= len(rows)]
    if bad:
        raise SystemExit(f"steps {bad} are outside the trial's 0..{len(rows)}")
    print("\n".join(changes(rows)))
    out = args.out or args.eval_dir / f"trial_{args.trial:02d}_strip.png"
    print(f"wrote {write_strip(frames, rows, steps, out)}")


if __name__ == "__main__":
    main()
