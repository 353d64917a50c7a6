"""Overlay the highest goal score per Algorithm-1 attempt of several runs (one panel a stage).

Each argument is ``LABEL=RUN``, where RUN is a main-job run folder, a ladder folder (its
rung-3/4 runs are searched) or any folder holding a ``train/attempts.jsonl``. Prints per
run and stage: attempts, the share whose peak passed α, the answers, and the attempts after
the last one above α (a collapsed classifier asks nothing again). Per run it also counts,
in the loop's own recorded frames (``train/online_data``), those with the cup in the
fingers and those where each stage's predicate held: a diagnostic that reads the simulator's
recorded state, never part of AVID's reward.

    PYTHONPATH=. .venv/bin/python benchmarks/plot_attempt_peaks.py --out peaks.png \\
        paper=outputs/runs/a restart=outputs/runs/b [--alpha 0.8]

The threshold drawn is the first run's ``algorithm.alpha`` unless ``--alpha`` says
otherwise; the attempts whose best frame was shown to the person
(``algorithm.query_peak_above``) are marked with the answer.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np

from avid_rl.data.storage import load_frames
from avid_rl.learning.evaluate import plot_attempt_peaks, read_attempt_log
from avid_rl.learning.oracles import read_query_log
from avid_rl.learning.stagewise import DATA_DIR, QUERY_LOG


def _attempt_log(run: Path) -> Path:
    found = sorted(run.glob("**/train/attempts.jsonl"))
    if not found:
        raise SystemExit(f"no train/attempts.jsonl under {run} (is it an AVID run folder?)")
    return found[0]


def _run_alpha(train_dir: Path) -> float:
    """The run's algorithm.alpha (its train/config.json), 0.8 (the paper's) without one."""
    config = train_dir / "config.json"
    if config.is_file():
        alpha = json.loads(config.read_text()).get("algorithm.alpha")
        if alpha is not None:
            return float(alpha)
    return 0.8


def online_truth(train_dir: Path) -> str:
    """What the loop's own frames held, by the simulator's recorded state."""
    chunks = sorted((train_dir / DATA_DIR).glob("chunk_*"))
    if not chunks:
        return "no online frames"
    states = [load_frames(c)[0]["state"] for c in chunks]
    total = sum(len(st["grip"]) for st in states)
    held = sum(int(st["cup_grasped"].bool().sum()) for st in states if "cup_grasped" in st.keys())
    done = np.sum([st["predicates"].bool().sum(0).numpy() for st in states], axis=0)
    return (f"{total} online frames: cup in the fingers in {held}, each stage's predicate "
            f"held in {done.tolist()}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=RUN_FOLDER")
    ap.add_argument("--out", default="attempt_peaks.png")
    ap.add_argument("--alpha", type=float, default=None,
                    help="the threshold drawn (default: the first run's algorithm.alpha)")
    args = ap.parse_args(argv)
    runs, queries = {}, {}
    for spec in args.runs:
        label, sep, folder = spec.partition("=")
        if not sep:
            raise SystemExit(f"expected LABEL=RUN_FOLDER, got {spec!r}")
        log = _attempt_log(Path(folder))
        runs[label] = read_attempt_log(log)
        queries[label] = (read_query_log(log.parent / QUERY_LOG)
                          if (log.parent / QUERY_LOG).is_file() else [])
        if args.alpha is None:
            args.alpha = _run_alpha(log.parent)
        forward = [r for r in runs[label] if not r.get("reverse")]  # what the plot shows
        for stage in sorted({int(r["stage"]) for r in forward}):
            fwd = [r for r in forward if int(r["stage"]) == stage]
            peak = np.array([float(r.get("max_prob", np.nan)) for r in fwd])
            above = np.flatnonzero(peak > args.alpha)
            outcomes = {o: sum(r["outcome"] == o for r in fwd) for o in
                        ("success", "failure", "none", "intervention")}
            after = len(fwd) - 1 - above[-1] if len(above) else len(fwd)
            print(f"{label:>12s} stage {stage}: {len(fwd)} attempts, peak > α in "
                  f"{len(above) / max(1, len(fwd)):.0%}, outcomes {outcomes}, "
                  f"{after} attempts after the last peak above α  ({log})")
        print(f"{label:>12s} {online_truth(log.parent)}")
    png = plot_attempt_peaks(runs, args.out, alpha=args.alpha, queries=queries)
    print(f"wrote {png}\nrerun: PYTHONPATH=. .venv/bin/python {shlex.join(sys.argv)}")


if __name__ == "__main__":
    main()
