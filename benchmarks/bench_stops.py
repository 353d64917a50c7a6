"""Where AVID's evaluation leaves ``reach``'s stage 1, and how far from the goal it stops.

A diagnostic behind docs/diagnose.md ("Where the evaluation stops"). It runs the main
job's evaluation trials (:func:`avid_rl.learning.evaluate.run_policy_trial`, the one
success rule) with the cached phases of the given overrides and no online training, and
reads the simulator's state at the end of each trial: the tcp's offset from the cup's
bottom, and the distance from there to the stage-1 window (within 2 cm of the cup's axis,
3–8 cm above its bottom). Each trial is then one of: held (stage 1 passed), a **false
stop** (C_1 passed alpha on the first try, inside the attempt, away from the window),
unrecoverable, or other (timed out over its tries). It also gives how many pixels apart the
tcp and the window's centre are in the 64 x 64 image (projected with the lab's camera).
Nothing here feeds AVID: it reads the simulator, so it is a diagnostic only. Use tuning
seeds (30000+), never the evaluation seeds.

``--stop-with OVERRIDES`` plans on the config's classifiers but decides "stage done"
(C > alpha) with the classifiers of the config plus these overrides (e.g. the paper's
hard labels, ``classifier.train.approach_positives=0``).

Usage (figures in docs/diagnose.md):

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_stops.py --trials 100 -- \\
        task=reach +task.sim.cup_spread=0.3 translator=oracle [overrides]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

import avid_rl  # noqa: F401  (torch before dm_control)
from avid_rl.sim.tasks.reach import AT_CUP_HEIGHT, AT_CUP_RADIUS

# reach's stage-1 predicate, in cm
WINDOW_RADIUS_CM = 100 * AT_CUP_RADIUS
WINDOW_HEIGHT_CM = (100 * AT_CUP_HEIGHT[0], 100 * AT_CUP_HEIGHT[1])


def distance_to_window(offset_cm: list[float]) -> float:
    """cm from the tcp's offset (x, y, z from the cup's bottom) to the stage-1 window."""
    x, y, z = offset_cm
    lo, hi = WINDOW_HEIGHT_CM
    dxy = max(0.0, math.hypot(x, y) - WINDOW_RADIUS_CM)
    return math.hypot(dxy, max(0.0, lo - z, z - hi))


def plot_offsets(rows: list[dict], path: Path) -> Path:
    """PNG: where each trial ended, tcp - cup bottom, from the side (y, z) and from above
    (x, y), coloured by how it ended, with the stage-1 window drawn in."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"held": "tab:green", "false stop": "tab:red", "unrecoverable": "tab:gray",
               "other": "tab:blue"}
    fig, (side, top) = plt.subplots(1, 2, figsize=(9, 4))
    lo, hi = WINDOW_HEIGHT_CM
    r = WINDOW_RADIUS_CM
    for kind, colour in colours.items():
        pts = np.array([row["offset_cm"] for row in rows if row["kind"] == kind]).reshape(-1, 3)
        side.scatter(pts[:, 1], pts[:, 2], s=14, color=colour, label=f"{kind} ({len(pts)})")
        top.scatter(pts[:, 0], pts[:, 1], s=14, color=colour)
    side.add_patch(plt.Rectangle((-r, lo), 2 * r, hi - lo, fill=False, lw=1.5))
    top.add_patch(plt.Circle((0, 0), r, fill=False, lw=1.5))
    side.set(xlabel="y from the cup's axis (cm; + is away from the camera)",
             ylabel="height above the cup's bottom (cm)", title="from the side",
             xlim=(-10, 10), ylim=(-2, 20))
    top.set(xlabel="x from the cup's axis (cm)", ylabel="y (cm)", title="from above",
            xlim=(-10, 10), ylim=(-10, 10), aspect="equal")
    side.legend(fontsize=7, loc="upper right")
    fig.suptitle("where each evaluation trial ended (black: the stage-1 window)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--seed", type=int, default=30000, help="first trial seed (tuning: 30000+)")
    p.add_argument("--stop-with", nargs="*", default=None, metavar="OVERRIDE",
                   help="decide C > alpha with the classifiers of these extra overrides")
    p.add_argument("--out", default="outputs/bench/stops.json")
    p.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    args = p.parse_args()

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir
    from avid_rl.learning.evaluate import LatentStagePolicy, classifier_prob, run_policy_trial
    from avid_rl.runs.components import (
        LatentModel,
        algorithm_cfg,
        build_planner,
        robot_env,
        to_plain,
    )
    from avid_rl.runs.phases import trained_components

    t0 = time.monotonic()
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=args.overrides)
        stop_cfg = (compose("config", overrides=[*args.overrides, *args.stop_with])
                    if args.stop_with else None)
    if cfg.task.name != "reach":
        raise SystemExit(f"bench_stops reads reach's stage-1 window; got task={cfg.task.name}")
    _, _, world_model, classifiers = trained_components(cfg)
    env = robot_env(cfg, int(cfg.seed) + 1, world_model, classifiers)
    model = LatentModel(world_model, to_plain(cfg.world_model.train), Path(args.out).parent)
    policy = LatentStagePolicy(model, classifiers, build_planner(cfg, world_model),
                               int(env.action_dim))
    if stop_cfg is not None:
        stop_classifiers = trained_components(stop_cfg)[3]
        policy.prob = lambda px, st, s: classifier_prob(stop_classifiers,
                                                        policy._latent(px, st), s)
    last: dict = {}
    env_step = env.step

    def step(action, goal):
        pixels, state = env_step(action, goal=goal)
        last["state"] = state
        return pixels, state

    env.step = step
    # the camera is fixed: a second copy of the lab gives its pose for projecting points
    from avid_rl.envs.avid_env import make_env
    from avid_rl.sim.arena import project_points

    lab = make_env(cfg, "robot", seed=0).composer_env
    lab.reset()
    camera, size = lab.task.root_entity.camera, int(cfg.env.image_size)

    def pixels_apart(a: np.ndarray, b: np.ndarray) -> float:
        uv = project_points(lab.physics, camera, np.stack([a, b]), size)
        return float(np.linalg.norm(uv[0] - uv[1]))

    algo = algorithm_cfg(cfg)
    rows = []
    for i in range(args.trials):
        r = run_policy_trial(env, policy, algo, seed=args.seed + i, trial=i)
        st = last["state"]
        ee, cup = (np.asarray(st[k], dtype=np.float64).reshape(-1) for k in ("ee_pos", "cup_pos"))
        off = [round(100 * float(v), 1) for v in ee - cup]
        centre = cup + np.array([0.0, 0.0, sum(WINDOW_HEIGHT_CM) / 200])
        if r.stages_passed >= 1:
            kind = "held"
        elif r.unrecoverable:
            kind = "unrecoverable"
        elif r.tries == [1] and r.steps < algo.attempt_steps:
            kind = "false stop"
        else:
            kind = "other"
        rows.append(dict(seed=args.seed + i, kind=kind, reached=r.first_step[0] >= 0,
                         steps=r.steps, tries=r.tries, offset_cm=off,
                         to_window_cm=round(distance_to_window(off), 1),
                         # in the 64 x 64 image: tcp against the window's centre
                         px_from_centre=round(pixels_apart(ee, centre), 1)))
    counts = {k: sum(r["kind"] == k for r in rows)
              for k in ("held", "false stop", "unrecoverable", "other")}
    stops = sorted(r["to_window_cm"] for r in rows if r["kind"] == "false stop")
    stop_px = sorted(r["px_from_centre"] for r in rows if r["kind"] == "false stop")
    summary = dict(trials=args.trials, **counts, reached=sum(r["reached"] for r in rows),
                   false_stops_within_1cm=sum(d <= 1 for d in stops),
                   false_stops_within_2cm=sum(d <= 2 for d in stops),
                   false_stop_median_cm=stops[len(stops) // 2] if stops else None,
                   false_stop_median_px=stop_px[len(stop_px) // 2] if stop_px else None,
                   wall_s=round(time.monotonic() - t0, 1))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"summary": summary, "trials": rows,
                               "overrides": args.overrides, "stop_with": args.stop_with},
                              indent=1))
    picture = plot_offsets(rows, out.with_suffix(".png"))
    print("trials:", summary)
    print("false stops, cm from the window:", stops)
    print("false stops, pixels from the window's centre in the image:", stop_px)
    print(f"wrote {out} and {picture}. Rerun: MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python "
          f"benchmarks/bench_stops.py --trials {args.trials} --seed {args.seed} -- "
          + " ".join(args.overrides))


if __name__ == "__main__":
    main()
