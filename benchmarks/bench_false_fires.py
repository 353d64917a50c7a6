"""Where rung 2's privileged "cup picked up" classifier fires on frames that are not picked up.

A diagnostic behind docs/diagnose.md ("What the privileged C_1 fires on"). It trains the
ladder's privileged classifiers (:func:`avid_rl.diagnostics.ladder.privileged_classifiers`:
the simulator's stage labels of the robot frames, every 5th episode held out) on the
cached world model of the given overrides, and sorts the held-out frames where C_stage
passes alpha by what the simulator says is there:

* **picked**: the predicate holds (a true fire);
* **held low**: the cup is in the fingers but not yet lifted ``lift_height`` (the label's
  own boundary);
* **closed on nothing**: fingers closed (closure >= 0.5), no cup in them;
* **open**: fingers open, no cup in them.

For each it prints how many, and the median tcp distance from the cup and tcp height
(cm), and for coffee how many of each robot dataset's positive frames (all episodes) hold
the tcp by the machine's slot. ``--figure`` writes a picture: the highest-scoring false
fires (top rows) above true fires (bottom row), each 64 x 64 frame enlarged 3x.
Everything here reads the simulator's state: it is a diagnostic only, never AVID's reward.

Usage (stage 1 of coffee; cup retrieval's "cup picked up" is ``--stage 4``):

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_false_fires.py \\
        [--figure docs/img/coffee_false_fires.png] -- task=coffee [overrides]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

import avid_rl  # noqa: F401  (torch before dm_control)
from avid_rl.sim.props import CUP_GRASP_HEIGHT

CLOSED = 0.5  # finger closure from which the fingers count as closed
NEAR_SLOT = 0.10  # m: "by the machine", the tcp this near the slot (xy)


def fire_breakdown(fires: torch.Tensor, positive: torch.Tensor, held: torch.Tensor,
                   closed: torch.Tensor, tcp_to_cup: torch.Tensor, tcp_z: torch.Tensor
                   ) -> dict[str, dict[str, float]]:
    """Count the fires ``[N]`` (bool) per category, with the median tcp-cup distance and
    tcp height (cm) in each; the categories partition the fires."""
    groups = {"picked": positive, "held low": ~positive & held,
              "closed on nothing": ~positive & ~held & closed,
              "open": ~positive & ~held & ~closed}
    out = {}
    for name, mask in groups.items():
        m = fires & mask
        n = int(m.sum())
        out[name] = {"fires": n, "frames": int(mask.sum()),
                     "tcp_to_cup_cm": float(100 * tcp_to_cup[m].median()) if n else float("nan"),
                     "tcp_z_cm": float(100 * tcp_z[m].median()) if n else float("nan")}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--stage", type=int, default=1, help="the cup-picked-up stage")
    parser.add_argument("--figure", default=None, help="PNG of false (top) and true fires")
    parser.add_argument("--out", default="outputs/bench/false_fires.json")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    args = parser.parse_args()

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir, keys
    from avid_rl.diagnostics import ladder

    start = time.time()
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=["preset=quick", *args.overrides])
    data, _, model, train, held_out = ladder.privileged_inputs(cfg, Path(args.out).parent)
    clf = ladder.privileged_classifiers(cfg, train, model.encode)
    pixels = held_out.get(keys.PIXELS)
    with torch.no_grad():
        latents = torch.cat([model.encode(p) for p in pixels.split(256)])
        score = clf.prob(latents, args.stage).flatten()
    alpha = float(cfg.algorithm.alpha)
    state = held_out.get(keys.STATE)
    positive = ladder.stage_labels(held_out)[:, args.stage]
    tcp, cup = state.get("ee_pos"), state.get("cup_pos")
    grasp_point = cup.clone()
    grasp_point[:, 2] += CUP_GRASP_HEIGHT
    table = fire_breakdown(score > alpha, positive, state.get("cup_grasped").flatten() > 0.5,
                           state.get("grip").flatten() >= CLOSED,
                           (tcp - grasp_point).norm(dim=-1), tcp[:, 2])
    fires = int((score > alpha).sum())
    print(f"{cfg.task.name}, stage {args.stage}, held-out frames {len(score)}, C > {alpha}: "
          f"{fires} fires, {int(positive.sum())} positive frames")
    print("| fired on | fires | of frames | median tcp from the cup's grasp point | median "
          "tcp height |\n|---|---|---|---|---|")
    for name, row in table.items():
        print(f"| {name} | {row['fires']} | {row['frames']} | {row['tcp_to_cup_cm']:.1f} cm | "
              f"{row['tcp_z_cm']:.1f} cm |")
    if "slot_pos" in state.keys():  # coffee: where the positives lie against the machine
        for name, frames in zip(("random data", "robot demos"), ladder._robot_frames(data),
                                strict=True):
            st = frames.get(keys.STATE)
            pos = st.get("predicates")[:, args.stage - 1].bool()
            near = (st.get("ee_pos")[:, :2] - st.get("slot_pos")[:, :2]).norm(dim=-1) < NEAR_SLOT
            print(f"{name}: {int(pos.sum())} frames where stage {args.stage} holds, "
                  f"{int((pos & near).sum())} of them with the tcp within "
                  f"{100 * NEAR_SLOT:.0f} cm (xy) of the slot")
    if args.figure:
        import imageio.v3 as iio

        from avid_rl.data.preview import image_grid

        cols = 8
        false_idx = torch.nonzero((score > alpha) & ~positive).flatten()
        true_idx = torch.nonzero((score > alpha) & positive).flatten()
        false_idx = false_idx[score[false_idx].argsort(descending=True)][: 2 * cols]
        true_idx = true_idx[score[true_idx].argsort(descending=True)][:cols]
        blank = torch.full_like(pixels[0], 255)
        rows = []
        for idx in (false_idx[:cols], false_idx[cols:], true_idx):
            row = [pixels[i] for i in idx.tolist()] + [blank] * (cols - len(idx))
            rows.append(torch.stack(row))
        grid = image_grid(torch.stack(rows).numpy())
        grid = np.repeat(np.repeat(grid, 3, 0), 3, 1)
        Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(args.figure, grid)
        print("figure:", args.figure, "(rows 1-2: highest-scoring false fires; row 3: true fires)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"overrides": args.overrides, "stage": args.stage,
                               "alpha": alpha, "breakdown": table}, indent=2))
    print(f"wrote {out} ({time.time() - start:.1f} s). Rerun: MUJOCO_GL=egl PYTHONPATH=. "
          f".venv/bin/python benchmarks/bench_false_fires.py [--stage S] [--figure PNG] "
          f"-- task=coffee [overrides]")


if __name__ == "__main__":
    main()
