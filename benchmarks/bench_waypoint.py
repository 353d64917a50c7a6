"""How a rung-2 waypoint's classifier scores the frames around the cup (at_cup, above_cup).

A diagnostic behind docs/diagnose.md ("A waypoint at the cup"). It trains the waypoint
classifier exactly as rung 2 does (:func:`avid_rl.diagnostics.ladder.waypoint_classifier`:
``--waypoint at_cup``, the open fingers around the standing cup, or ``above_cup``, over its
rim; from the simulator's state of the robot frames, every 5th episode held out) on the
cached world model of the given overrides and prints

* its held-out ROC AUC and precision / recall at ``algorithm.alpha`` (and at 0.95), with
  the positives' share of the held-out frames;
* its median score over all robot frames with the cup standing and not held, by the
  tcp's height above the cup's bottom for the frames over the cup's axis (within 2 cm),
  and by the tcp's distance from the axis for the frames in the waypoint's height window:
  whether "over the cup" and "around the cup" get different scores;
* what the latent itself holds of the relation: an MLP probe (``bench_latent_probe.fit_probe``)
  from the latent to the tcp's offset from the cup's grasp point, the tcp and the cup's
  position, fit on the training episodes' frames with the cup standing and not held and
  scored on the held-out ones: R^2 per axis and the median / 90th-percentile error in cm,
  over all those frames and over those within 10 cm (xy) of the cup, where the waypoint's
  2 cm window has to be told apart from the hover and the near miss.

``--pixel-steps N`` adds the ceiling: the world model's own conv encoder trained *supervised*
on the same training frames' pixels to the same quantities for N steps
(``bench_latent_probe.fit_pixel_probe``), scored on the same held-out frames. What the
frames hold of the relation, against what the latent holds.

``--placed N`` trains the classifier with rung 2's ``diagnose.waypoint_frames`` as well (N
frames with the open fingers placed by IK near the standing cup,
:mod:`avid_rl.diagnostics.placed`) and also scores 1,000 placed frames of other scenes.

Everything here reads the simulator's state: it is a diagnostic only, never AVID's reward.

Usage:

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_waypoint.py \\
        [--waypoint above_cup] [--placed 4000] [--pixel-steps 3000] \\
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
NEAR_CUP = 0.10  # m (xy): the probe's "near the cup" frames


def probe_errors(pred: torch.Tensor, y_held: torch.Tensor,
                 near: torch.Tensor) -> dict[str, object]:
    """Held-out R^2 per column of a probe's predictions ``pred`` of ``y_held``, the median /
    90th-percentile Euclidean error (cm) over all rows and over the ``near`` ones, and the
    median absolute error per axis (cm) over the ``near`` ones."""
    from bench_latent_probe import r2_score

    diff = 100 * (pred - y_held)
    err = diff.norm(dim=1)
    row: dict[str, object] = {"r2": r2_score(pred, y_held)}
    for name, m in (("all", torch.ones_like(near)), ("near", near)):
        e = err[m]
        row[name] = {"frames": int(m.sum()),
                     "median_cm": round(float(e.median()), 2) if len(e) else float("nan"),
                     "p90_cm": round(float(e.quantile(0.9)), 2) if len(e) else float("nan")}
    row["near_axis_median_cm"] = [round(float(v), 2) for v in diff[near].abs().median(0).values]
    return row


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
    parser.add_argument("--waypoint", default="at_cup", choices=["at_cup", "above_cup"])
    parser.add_argument("--placed", type=int, default=0,
                        help="train the classifier with this many frames placed near the cup "
                             "as well (rung 2's diagnose.waypoint_frames) and score 1,000 "
                             "more, placed from other scenes")
    parser.add_argument("--pixel-steps", type=int, default=0,
                        help="also train the conv encoder supervised on pixels -> the "
                             "probe's quantities for this many steps: the frames' ceiling")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    args = parser.parse_args()

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir, keys
    from avid_rl.diagnostics import ladder
    from avid_rl.sim.props import CUP_GRASP_HEIGHT
    from avid_rl.sim.tasks import UPRIGHT_COS

    start = time.time()
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=["preset=quick", *args.overrides])
    data, _, model, train, held_out = ladder.privileged_inputs(cfg, Path(args.out).parent)
    placed = None
    if args.placed:
        from avid_rl.diagnostics.placed import SEED_OFFSET, near_cup_frames

        placed = near_cup_frames(cfg, args.placed, int(cfg.seed) + SEED_OFFSET, [args.waypoint])
    clf = ladder.waypoint_classifier(cfg, train, args.waypoint, model.encode, placed)

    def encoded(frames) -> torch.Tensor:
        with torch.no_grad():
            return torch.cat([model.encode(p) for p in frames.get(keys.PIXELS).split(256)])

    def scores_of(z: torch.Tensor) -> np.ndarray:
        with torch.no_grad():
            return clf.prob(z, 1).flatten().numpy()

    def standing(frames) -> torch.Tensor:
        """The frames with the cup upright and not held."""
        s = frames.get(keys.STATE)
        return ((s.get("cup_upright").flatten() >= UPRIGHT_COS)
                & (s.get("cup_grasped").flatten() < 0.5))

    z_train, z_held = encoded(train), encoded(held_out)  # each frame encoded once
    held_scores = scores_of(z_held)
    truth = ladder.waypoint_labels(held_out, args.waypoint).numpy()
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
    print(f"{cfg.task.name}: the {args.waypoint} waypoint classifier, held out: "
          f"{summary['held_out_positives']} positives of {summary['held_out_frames']} frames, "
          f"ROC AUC {summary['roc_auc']:.3f}")
    for threshold in (alpha, 0.95):
        row = summary[f"at_{threshold:g}"]
        print(f"  C > {threshold:g}: {row['fires']} fires, precision {row['precision']:.2f}, "
              f"recall {row['recall']:.2f}")

    if args.placed:  # new scenes: what the classifier makes of placed frames it never saw
        more = near_cup_frames(cfg, 1000, int(cfg.seed) + SEED_OFFSET + 1, [args.waypoint])
        inside = ladder.waypoint_labels(more, args.waypoint).numpy()
        more_scores = scores_of(encoded(more))
        summary["placed_held_out"] = {
            "frames": len(inside), "positives": int(inside.sum()),
            "roc_auc": roc_auc(inside, more_scores),
            "median_inside": float(np.median(more_scores[inside])),
            "median_outside": float(np.median(more_scores[~inside]))}
        row = summary["placed_held_out"]
        print(f"  trained with {args.placed} placed frames; on 1,000 placed frames of other "
              f"scenes: ROC AUC {row['roc_auc']:.3f}, median C inside {row['median_inside']:.3f}"
              f", outside {row['median_outside']:.3f}")

    frames = torch.cat([train, held_out])
    scores = scores_of(torch.cat([z_train, z_held]))
    st = frames.get(keys.STATE)
    tcp, cup = st.get("ee_pos").numpy(), st.get("cup_pos").numpy()
    free = standing(frames).numpy()
    offset = np.linalg.norm(tcp[:, :2] - cup[:, :2], axis=1)
    height = tcp[:, 2] - cup[:, 2]
    lo, hi = ladder.waypoint_height(args.waypoint)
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

    on_train, on_held = standing(train), standing(held_out)
    tr, he = train[on_train], held_out[on_held]
    z_tr, z_he = z_train[on_train], z_held[on_held]
    grasp = torch.tensor([0.0, 0.0, CUP_GRASP_HEIGHT])

    def quantities(fr) -> dict[str, torch.Tensor]:
        s = fr.get(keys.STATE)
        tcp_, cup_ = s.get("ee_pos").float(), s.get("cup_pos").float()
        return {"tcp_minus_grasp_point": tcp_ - cup_ - grasp, "tcp": tcp_, "cup_xy": cup_[:, :2]}

    q_tr, q_he = quantities(tr), quantities(he)
    near = q_he["tcp_minus_grasp_point"][:, :2].norm(dim=1) < NEAR_CUP
    from bench_latent_probe import fit_probe  # this folder is on sys.path as a script

    probes: dict[str, dict] = {}
    for name in q_tr:
        probe = fit_probe(z_tr, q_tr[name])
        with torch.no_grad():
            probes[name] = probe_errors(probe(z_he), q_he[name], near)
    readers = {"latent (MLP probe)": probes}
    if args.pixel_steps:  # one supervised conv for all quantities, split by column
        from bench_latent_probe import fit_pixel_probe

        read = fit_pixel_probe(tr.get(keys.PIXELS), torch.cat(list(q_tr.values()), 1),
                               args.pixel_steps, int(cfg.world_model.build.channels),
                               int(cfg.seed))
        cols = torch.cat([torch.full((v.shape[1],), i) for i, v in enumerate(q_tr.values())])
        pred = read(he.get(keys.PIXELS))
        readers[f"pixels (supervised conv, {args.pixel_steps} steps)"] = {
            name: probe_errors(pred[:, cols == i], q_he[name], near)
            for i, name in enumerate(q_tr)}
    print(f"what the latent holds ({len(tr)} training / {len(he)} held-out frames with the "
          f"cup standing; near = within {100 * NEAR_CUP:.0f} cm of the cup in xy):")
    print("| reader | quantity | held-out R^2 per axis | error, median / 90 % (cm) | near the "
          "cup | near, per axis (cm) |")
    print("|---|---|---|---|---|---|")
    for reader, rows in readers.items():
        for name, row in rows.items():
            a, n = row["all"], row["near"]
            print(f"| {reader} | {name} | {row['r2']} | {a['median_cm']} / {a['p90_cm']} | "
                  f"{n['median_cm']} / {n['p90_cm']} ({n['frames']} frames) | "
                  f"{row['near_axis_median_cm']} |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"overrides": args.overrides, "waypoint": args.waypoint,
                               "held_out": summary,
                               "by_height": by_height, "by_offset": by_offset,
                               "probe": probes,
                               "pixel_probe": readers.get(
                                   f"pixels (supervised conv, {args.pixel_steps} steps)")},
                              indent=2))
    print(f"wrote {out} ({time.time() - start:.1f} s). Rerun: MUJOCO_GL=egl PYTHONPATH=. "
          f".venv/bin/python benchmarks/bench_waypoint.py [--waypoint above_cup] "
          f"[--pixel-steps N] -- task=coffee threads=2 [overrides]")


if __name__ == "__main__":
    main()
