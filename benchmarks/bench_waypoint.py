"""How rung 2's ``at_cup`` waypoint classifier scores the frames around the cup.

A diagnostic behind docs/diagnose.md ("A waypoint at the cup"). It trains the waypoint
classifier exactly as rung 2 does (:func:`avid_rl.diagnostics.ladder.waypoint_classifier`:
the open fingers around the standing cup, from the simulator's state of the robot frames,
every 5th episode held out) on the cached world model of the given overrides and prints

* its held-out ROC AUC and precision / recall at ``algorithm.alpha`` (and at 0.95), with
  the positives' share of the held-out frames;
* its median score over all robot frames with the cup standing and not held, by the
  tcp's height above the cup's bottom for the frames over the cup's axis (within 2 cm),
  and by the tcp's distance from the axis for the frames in the waypoint's height window:
  whether "over the cup" and "around the cup" get different scores.

Everything here reads the simulator's state: it is a diagnostic only, never AVID's reward.

Usage:

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_waypoint.py \\
        -- task=coffee threads=2 [overrides]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

import avid_rl  # noqa: F401  (torch before dm_control)

HEIGHT_BANDS = ((0.03, 0.08), (0.08, 0.12), (0.12, 0.16), (0.16, 0.22), (0.22, 0.40))
OFFSET_BANDS = ((0.0, 0.02), (0.02, 0.04), (0.04, 0.07), (0.07, 0.12), (0.12, 1.0))


def roc_auc(labels: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve (the Mann-Whitney statistic; ties count half)."""
    labels = labels.astype(bool)
    n1, n0 = int(labels.sum()), int((~labels).sum())
    if n1 == 0 or n0 == 0:
        return float("nan")
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores))
    ranks[order] = np.arange(1, len(scores) + 1)
    for value in np.unique(scores):  # average ranks over ties
        tie = scores == value
        ranks[tie] = ranks[tie].mean()
    return float((ranks[labels].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def banded_medians(scores: np.ndarray, mask: np.ndarray, values: np.ndarray,
                   bands: tuple[tuple[float, float], ...]) -> list[dict[str, float]]:
    """Per band [lo, hi) of ``values``, how many ``mask`` frames fall in it and their
    median score."""
    rows = []
    for lo, hi in bands:
        m = mask & (values >= lo) & (values < hi)
        rows.append({"lo": lo, "hi": hi, "frames": int(m.sum()),
                     "median": float(np.median(scores[m])) if m.any() else float("nan")})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="outputs/bench/waypoint.json")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    args = parser.parse_args()

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir, keys
    from avid_rl.diagnostics import ladder
    from avid_rl.sim.tasks.reach import AT_CUP_HEIGHT

    start = time.time()
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=["preset=quick", *args.overrides])
    data, _, model, train, held_out = ladder.privileged_inputs(cfg, Path(args.out).parent)
    clf = ladder.waypoint_classifier(cfg, train, "at_cup", model.encode)

    def scores_of(frames) -> np.ndarray:
        with torch.no_grad():
            z = torch.cat([model.encode(p) for p in frames.get(keys.PIXELS).split(256)])
            return clf.prob(z, 1).flatten().numpy()

    held_scores = scores_of(held_out)
    truth = ladder.waypoint_labels(held_out, "at_cup").numpy()
    alpha = float(cfg.algorithm.alpha)
    summary = {"held_out_frames": len(truth), "held_out_positives": int(truth.sum()),
               "roc_auc": roc_auc(truth, held_scores)}
    for threshold in (alpha, 0.95):
        fires = held_scores > threshold
        tp = int((fires & truth).sum())
        summary[f"at_{threshold:g}"] = {
            "fires": int(fires.sum()),
            "precision": tp / int(fires.sum()) if fires.any() else float("nan"),
            "recall": tp / int(truth.sum()) if truth.any() else float("nan")}
    print(f"{cfg.task.name}: the at_cup waypoint classifier, held out: "
          f"{summary['held_out_positives']} positives of {summary['held_out_frames']} frames, "
          f"ROC AUC {summary['roc_auc']:.3f}")
    for threshold in (alpha, 0.95):
        row = summary[f"at_{threshold:g}"]
        print(f"  C > {threshold:g}: {row['fires']} fires, precision {row['precision']:.2f}, "
              f"recall {row['recall']:.2f}")

    frames = torch.cat([train, held_out])
    scores = scores_of(frames)
    st = frames.get(keys.STATE)
    tcp, cup = st.get("ee_pos").numpy(), st.get("cup_pos").numpy()
    free = ((st.get("cup_upright").flatten().numpy() >= np.cos(np.deg2rad(15.0)))
            & (st.get("cup_grasped").flatten().numpy() < 0.5))
    offset = np.linalg.norm(tcp[:, :2] - cup[:, :2], axis=1)
    height = tcp[:, 2] - cup[:, 2]
    lo, hi = AT_CUP_HEIGHT
    by_height = banded_medians(scores, free & (offset <= 0.02), height, HEIGHT_BANDS)
    by_offset = banded_medians(scores, free & (height >= lo) & (height <= hi), offset,
                               OFFSET_BANDS)
    print("all robot frames, cup standing and not held (train and held out):")
    print("| tcp over the cup's axis (<= 2 cm), height above its bottom | frames | median C |")
    print("|---|---|---|")
    for r in by_height:
        print(f"| {100 * r['lo']:.0f}-{100 * r['hi']:.0f} cm | {r['frames']} | "
              f"{r['median']:.3f} |")
    print(f"| tcp {100 * lo:.0f}-{100 * hi:.0f} cm up, distance from the cup's axis | frames "
          f"| median C |")
    print("|---|---|---|")
    for r in by_offset:
        print(f"| {100 * r['lo']:.0f}-{100 * r['hi']:.0f} cm | {r['frames']} | "
              f"{r['median']:.3f} |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"overrides": args.overrides, "held_out": summary,
                               "by_height": by_height, "by_offset": by_offset}, indent=2))
    print(f"wrote {out} ({time.time() - start:.1f} s). Rerun: MUJOCO_GL=egl PYTHONPATH=. "
          f".venv/bin/python benchmarks/bench_waypoint.py -- task=coffee threads=2 [overrides]")


if __name__ == "__main__":
    main()
