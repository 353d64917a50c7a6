"""Does the latent hold the finger closure, and does C_goal read it?

With ``world_model.build.proprio_head=latent`` the latent's first coordinates are the
robot's own readings (tcp x, y, z, finger closure), standardised. This encodes the robot's
random frames of the collect cache and reports, per closure band of the *real* gripper
(open, holding the cup, on some other object, closed on nothing, closed on nothing low
beside the cup), the latent's closure coordinate (median and 10th-90th percentiles) and
C_goal's success head (median, share above alpha), then sweeps the closure coordinate of
the stage's instruction positives, all else fixed, to show what C_goal asks of the fingers.
With ``--runs`` the frames are the robot's own online frames of finished runs instead, and
the bands are those of a handle (cup retrieval's stage 1): held with the bar between the
pads, held as a hook (fingers closed on each other), and the closed and the open near
misses within 5 cm of it.
The simulator's state only sorts the frames into bands: a diagnostic, never AVID's reward.
Runs on the cached phases (about 20 s once they exist); without overrides it takes the
oracle translator and that world model. Run:

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_closure_reading.py -- \\
        translator=oracle world_model.build.proprio_dim=4 world_model.build.proprio_head=latent \\
        world_model.train.proprio=10000 <classifier overrides>
    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_closure_reading.py \\
        --runs <run> [<run> ...] -- preset=long task=cup_retrieval <that run's overrides>
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

import avid_rl  # noqa: F401  (torch before dm_control)

CLOSURE = 3  # the finger closure's coordinate: keys.PROPRIO is (ee_pos x, y, z, grip)
# without overrides (``make bench``): the world model whose latent holds the readings
DEFAULT_OVERRIDES = ["translator=oracle", "world_model.build.proprio_dim=4",
                     "world_model.build.proprio_head=latent", "world_model.train.proprio=10000"]
SWEEP = (-1.0, -0.5, 0.0, 0.3, 0.6, 0.9, 1.2)


def bands(state) -> dict[str, np.ndarray]:
    """Masks of the random frames by the real gripper's closure (0 open .. 1 closed)."""
    grip = state["grip"][:, 0].numpy()
    out = {"open": grip < 0.3, "closed on nothing": grip > 0.9}
    if "cup_grasped" in state.keys():
        held = state["cup_grasped"][:, 0].numpy() > 0.5
        offset = (state["ee_pos"] - state["cup_pos"]).numpy()
        beside = (np.linalg.norm(offset[:, :2], axis=1) < 0.04) & (offset[:, 2] < 0.08)
        out["holding the cup"] = held
        out["on another object"] = (grip >= 0.3) & (grip <= 0.9) & ~held
        out["closed on nothing, low beside the cup"] = (grip > 0.9) & beside
    else:
        out["on an object"] = (grip >= 0.3) & (grip <= 0.9)
    return out


def handle_bands(frames: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    """Masks of online frames at a handle, by stage 1's predicate and the real closure."""
    from bench_handle_ceiling import HOOK  # this folder is on sys.path when run as a script

    held, grip = frames["held"].numpy(), frames["closure"].numpy()
    near = frames["dist"].numpy() < 0.05
    return {"held, bar between the pads": held & (grip <= HOOK),
            "held, hook": held & (grip > HOOK),
            "near miss, closed": ~held & near & (grip > HOOK),
            "near miss, open": ~held & near & (grip < 0.3),
            "open": grip < 0.3, "closed on nothing": ~held & (grip > HOOK)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--goal", type=int, default=1)
    parser.add_argument("--runs", nargs="+", default=None,
                        help="read these runs' online frames at the handle, not random data")
    parser.add_argument("overrides", nargs="*", help="main-job overrides (after --)")
    args = parser.parse_args()
    print("command:", " ".join([".venv/bin/python", *sys.argv]), flush=True)

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir
    from avid_rl.data.storage import load_frames
    from avid_rl.runs.phases import trained_components
    from avid_rl.threads import configure_threads

    args.overrides = args.overrides or DEFAULT_OVERRIDES
    preset = [] if any(o.startswith("preset=") for o in args.overrides) else ["preset=quick"]
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=[*preset, *args.overrides])
    if cfg.world_model.build.proprio_head != "latent":
        parser.error("needs world_model.build.proprio_head=latent (the latent's first "
                     "coordinates are then the robot's readings)")
    configure_threads(cfg.get("threads"))
    t0 = time.monotonic()
    summary, _, wm, clf = trained_components(cfg)
    random_frames, _ = load_frames(summary["data"]["robot_random"]["path"])
    random_grip = random_frames["state"]["grip"][:, 0].numpy()
    if args.runs:
        from bench_handle_ceiling import online_frames

        frames = online_frames(args.runs)
        pixels, grip, masks = frames["pixels"], frames["closure"].numpy(), handle_bands(frames)
    else:
        frames, grip = random_frames, random_grip
        pixels, masks = frames["pixels"], bands(frames["state"])
    with torch.no_grad():
        z = torch.cat([wm.encode(pixels[i:i + 512])[0] for i in range(0, len(pixels), 512)])
        success = clf.prob(z, args.goal).numpy()
    closure = z[:, CLOSURE].numpy()
    alpha = float(cfg.algorithm.alpha)
    # what the coordinate is trained towards: the reading standardised over the random data
    target = (grip - random_grip.mean()) / random_grip.std()
    rows = {}
    for name, mask in masks.items():
        if not mask.any():
            continue
        rows[name] = {"frames": int(mask.sum()),
                      "closure_median": round(float(np.median(grip[mask])), 2),
                      "target_median": round(float(np.median(target[mask])), 2),
                      "latent_closure_median": round(float(np.median(closure[mask])), 2),
                      "latent_closure_p10_p90": [round(float(np.percentile(closure[mask], q)), 2)
                                                 for q in (10, 90)],
                      "success_head_median": round(float(np.median(success[mask])), 3),
                      "share_above_alpha": round(float(np.mean(success[mask] > alpha)), 3)}
    pos = clf.positives[args.goal]
    hard = clf.positive_targets[args.goal] >= 1.0
    with torch.no_grad():
        zp = wm.encode(pos[hard])[0]
        sweep = {}
        for v in SWEEP:
            moved = zp.clone()
            moved[:, CLOSURE] = v
            sweep[str(v)] = round(float(clf.prob(moved, args.goal).mean()), 3)
    out = {"overrides": args.overrides, "runs": args.runs, "goal": args.goal, "alpha": alpha,
           "corr_latent_closure_vs_grip": round(float(np.corrcoef(closure, grip)[0, 1]), 3),
           "bands": rows,
           "instruction_positives_latent_closure": [round(float(x), 2) for x in zp[:, CLOSURE]],
           "success_head_on_positives_with_closure_set_to": sweep,
           "wall_s": round(time.monotonic() - t0, 1)}
    bench = Path("outputs/bench")
    bench.mkdir(parents=True, exist_ok=True)
    (bench / "closure_reading.json").write_text(json.dumps(out, indent=1))
    print(json.dumps({k: v for k, v in out.items() if k != "overrides"}, indent=1))


if __name__ == "__main__":
    main()
