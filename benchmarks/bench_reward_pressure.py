"""What the planner does with AVID's reward: the classifier under the planner's pressure.

Offline scores (``bench_classifiers.py``) ask how C_i rates frames someone else chose. The
planner chooses its own: it searches for whatever the world model predicts C_i likes
most. This runs the configured latent CEM on Algorithm 1's reward (``log C_goal`` of the
cached classifiers, or of a run's checkpoint with ``--run``) from tuning starts, re-planning
every step and never stopping, and reports per step:

- **model exploitation**: the plan's imagined ``log C`` k = 1, 4, 8 steps ahead against the
  ``log C`` of the frame really reached k steps later (a gap far above 0 = the planner
  exploits the model's errors; near 0 = the model predicts what the classifier will say);
- **where the reward leads**: the finger closure of the frames the planner reaches (open,
  on an object, closed on nothing), how far the tcp is from the cup (horizontal) and how
  high above its bottom, how often the tcp comes within 3 cm of the cup below 10 cm;
- **the stop under pressure**: how many reached frames the success head scores above
  alpha, how many of those are real goal frames (the stage's predicate), the first such
  step per start and whether it would have been a correct stop.

It writes ``outputs/bench/reward_pressure.json`` and a strip of the first start's frames
(``reward_pressure_start0.png``). The simulator's state only scores what happened: it is a
diagnostic, never AVID's reward. Starts come from the tuning seeds 20000+. Run:

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_reward_pressure.py \
        -- translator=oracle
    ... --starts 10 --steps 30 -- preset=long task=cup_retrieval translator=oracle
    ... --run outputs/runs/coffee/quick/avid/seed0 -- <the run's overrides>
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

TUNING_SEED = 20_000
OPEN, CLOSED = 0.3, 0.9  # finger closure: below OPEN open; above CLOSED closed on nothing
HORIZONS = (1, 4, 8)


def closure_band(grip: float) -> str:
    """The finger closure's band (the cup stops the fingers at about 0.43)."""
    return "open" if grip < OPEN else "closed on nothing" if grip > CLOSED else "on an object"


def run_start(env, model, wm, planner, reward, clf, goal: int, steps: int, seed: int
              ) -> tuple[list[dict], list[np.ndarray]]:
    """One start: ``steps`` MPC steps on ``reward``; per step what was imagined and reached."""
    px, st = env.reset(seed=seed)
    planner.reset()
    rows, frames = [], [np.asarray(px)]
    repeat = int(getattr(planner.planner, "action_repeat", 1))
    z = model.encode(torch.as_tensor(px)[None])
    for t in range(steps):
        action = planner.plan(z, reward).reshape(-1).clamp(-1, 1)
        # the plan as the model steps it: each of its actions held action_repeat steps
        plan = planner.planner.last_plan[0].repeat_interleave(repeat, 0)
        with torch.no_grad():
            latent, imagined = z.reshape(1, -1), []
            for k in range(plan.shape[0]):
                latent = wm.transition(latent, plan[k:k + 1])
                imagined.append(latent)
            imagined_log_c = reward(torch.cat(imagined)).numpy()
        px, st = env.step(action)
        frames.append(np.asarray(px))
        with torch.no_grad():
            z = model.encode(torch.as_tensor(px)[None])  # also the next step's start
            log_c, success = float(reward(z)), float(clf.prob(z, goal))
        row = {"t": t + 1, "imagined": imagined_log_c.tolist(), "log_c": log_c,
               "success_prob": success, "grip": float(st["grip"][0]),
               "goal_reached": bool(st["predicates"][goal - 1])}
        if "cup_pos" in st.keys():
            offset = (st["ee_pos"] - st["cup_pos"]).numpy()
            row["cup_xy_m"] = float(np.linalg.norm(offset[:2]))
            row["above_cup_m"] = float(offset[2])
        rows.append(row)
    return rows, frames


def summarise(runs: list[list[dict]], alpha: float) -> dict:
    """The figures the module docstring names, over all starts."""
    flat = [r for rows in runs for r in rows]
    gaps = {}
    for k in HORIZONS:
        diffs = [rows[t]["imagined"][k - 1] - rows[t + k - 1]["log_c"]
                 for rows in runs for t in range(len(rows) - k + 1)
                 if k <= len(rows[t]["imagined"])]
        if diffs:
            gaps[f"k={k}"] = round(float(np.mean(diffs)), 2)
    bands = [closure_band(r["grip"]) for r in flat]
    above = [r for r in flat if r["success_prob"] > alpha]
    first, correct = [], 0
    for rows in runs:
        hit = next((r for r in rows if r["success_prob"] > alpha), None)
        first.append(hit["t"] if hit else None)
        correct += bool(hit and hit["goal_reached"])
    out = {
        "imagined_minus_real_log_c": gaps,
        "median_real_log_c": round(float(np.median([r["log_c"] for r in flat])), 2),
        "closure_share": {b: round(bands.count(b) / len(bands), 2)
                          for b in ("open", "on an object", "closed on nothing")},
        "frames": len(flat),
        "frames_above_alpha": len(above),
        "of_them_real_goal_frames": sum(r["goal_reached"] for r in above),
        "of_them_closed_on_nothing": sum(r["grip"] > CLOSED for r in above),
        "first_step_above_alpha": first,
        "correct_first_stops": correct,
        "starts_reaching_goal": sum(any(r["goal_reached"] for r in rows) for rows in runs),
    }
    if "cup_xy_m" in flat[0]:
        near = [any(r["cup_xy_m"] < 0.03 and r["above_cup_m"] < 0.10 for r in rows)
                for rows in runs]
        out.update({
            "median_cup_xy_cm": round(100 * float(np.median([r["cup_xy_m"] for r in flat])), 1),
            "median_above_cup_cm": round(100 * float(np.median([r["above_cup_m"]
                                                                for r in flat])), 1),
            "starts_within_3cm_of_cup_below_10cm": sum(near),
        })
    return out


def write_strip(frames: list[np.ndarray], rows: list[dict], path: Path, every: int = 2) -> Path:
    """Every ``every``-th frame of one start, with C (success head) and the closure band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from avid_rl.files import save_figure

    picks = list(range(every, len(frames), every))[:12]
    fig, axes = plt.subplots(1, len(picks), figsize=(1.3 * len(picks), 1.7), squeeze=False)
    for ax, i in zip(axes[0], picks, strict=True):
        r = rows[i - 1]
        ax.imshow(frames[i])
        ax.set_title(f"t={i} C={r['success_prob']:.2f}\n{closure_band(r['grip'])}", fontsize=5)
        ax.axis("off")
    fig.subplots_adjust(wspace=0.05)
    return save_figure(fig, path, dpi=150, bbox_inches="tight")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--goal", type=int, default=1, help="the stage whose C_goal is the reward")
    parser.add_argument("--starts", type=int, default=8)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--run", default=None,
                        help="a run folder: score its checkpoint (after Algorithm 1) instead of "
                             "the cached phases (before it)")
    parser.add_argument("overrides", nargs="*", help="main-job overrides (after --)")
    args = parser.parse_args()
    if args.starts < 1 or args.steps < 8:
        parser.error("need --starts >= 1 and --steps >= 8 (the horizons compared go to 8)")
    print("command:", " ".join([".venv/bin/python", *sys.argv]), flush=True)

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir
    from avid_rl.envs.avid_env import make_env
    from avid_rl.learning.stagewise import load_trained, log_prob_reward
    from avid_rl.runs.components import LatentModel, SimRobot, build_planner, to_plain
    from avid_rl.runs.phases import trained_components
    from avid_rl.threads import configure_threads

    preset = [] if any(o.startswith("preset=") for o in args.overrides) else ["preset=quick"]
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=[*preset, *args.overrides])
    configure_threads(cfg.get("threads"))
    t0 = time.monotonic()
    _, _, wm, clf = trained_components(cfg)
    model = LatentModel(wm, to_plain(cfg.world_model.train), Path("outputs/bench/unused"))
    if args.run:
        train = Path(args.run) / "train"
        if not (train / "checkpoint.pt").exists():
            parser.error(f"--run {args.run}: no trained checkpoint at {train / 'checkpoint.pt'}")
        load_trained(train, model, clf)
    planner = build_planner(cfg, wm)
    reward = log_prob_reward(clf, args.goal)
    env = SimRobot(make_env(cfg, "robot", seed=int(cfg.seed) + 1))
    runs, strip = [], None
    for i in range(args.starts):
        rows, frames = run_start(env, model, wm, planner, reward, clf, args.goal, args.steps,
                                 TUNING_SEED + i)
        runs.append(rows)
        if i == 0:
            strip = (frames, rows)
        print(f"start {i}: first C > alpha at step "
              f"{next((r['t'] for r in rows if r['success_prob'] > cfg.algorithm.alpha), None)}, "
              f"goal reached at some step: {any(r['goal_reached'] for r in rows)}", flush=True)
    out = {"overrides": args.overrides, "run": args.run, "goal": args.goal,
           "alpha": float(cfg.algorithm.alpha), "starts": args.starts, "steps": args.steps,
           **summarise(runs, float(cfg.algorithm.alpha))}
    out["wall_s"] = round(time.monotonic() - t0, 1)
    bench = Path("outputs/bench")
    bench.mkdir(parents=True, exist_ok=True)
    (bench / "reward_pressure.json").write_text(json.dumps(out, indent=1))
    print("strip:", write_strip(*strip, bench / "reward_pressure_start0.png"))
    print(json.dumps({k: v for k, v in out.items() if k != "overrides"}, indent=1))


if __name__ == "__main__":
    main()
