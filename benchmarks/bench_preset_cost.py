"""What a preset costs on this machine: each phase's unit cost, timed, times the preset's counts.

For `preset=paper` on a CPU (the issue's "report how long it would take here"), and to
check that `preset=long` fits its 90 minutes before running it. Every unit cost is timed on
the main job's own data (the cached collect phase of the given overrides, collected here if
missing) with the preset's own networks and sizes:

* CycleGAN: seconds per optimisation step (batch and networks of ``translator``), times
  ``epochs x steps_per_epoch`` (``null``: one pass over the larger image set, as
  ``train_cyclegan`` resolves it);
* world model: seconds per step (``world_model.train.batch_size`` x ``seq_len``) times
  ``world_model.train.steps``;
* classifiers: one fit of ``classifier.train.steps`` on the robot frames (timed whole);
* Algorithm 1: every online image is one CEM plan (``search``) and one simulator step;
  retrainings are estimated as one per ``K x attempt_steps x every`` images (one per
  ``every``-th trigger, a trigger at the latest after K attempts), each ``model_steps``
  world-model steps, ``classifier_steps`` classifier steps and the negatives pool encoded;
* evaluation: its upper bound, every trial using all K tries of ``attempt_steps`` steps
  at every stage.

The estimate leaves out the pictures, checkpoints and reports (seconds). Compare it with
a measured run's wall time before trusting it for another preset.

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_preset_cost.py \
        [--preset paper] [--steps 6] [-- task=cup_retrieval ...]

Writes outputs/bench/preset_cost_<preset>_<task>.json.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import torch
from bench_planner import median_ms  # this folder is on sys.path when run as a script

import avid_rl  # noqa: F401  (torch before dm_control)


def timed(fn, repeats: int) -> float:
    """Median seconds of ``fn()`` (bench_planner's timer, after its two warm-up calls)."""
    return median_ms(fn, repeats) / 1e3


def fmt(seconds: float) -> str:
    return f"{seconds / 60:.1f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--steps", type=int, default=6, help="timed steps per unit cost")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    args = parser.parse_args()

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir, keys
    from avid_rl.runs.components import (
        algorithm_cfg,
        build_classifiers,
        build_planner,
        build_world_model,
        to_plain,
    )
    from avid_rl.runs.phases import collect_phase, encode, load_dataset
    from avid_rl.threads import configure_threads
    from avid_rl.translation.train import CycleGANTrainer, build_cyclegan, resolve_config
    from avid_rl.world_model.train import train_world_model

    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=[f"preset={args.preset}", *args.overrides])
    threads = configure_threads(cfg.get("threads"))
    t_start = time.monotonic()
    _, data = collect_phase(cfg)
    human = torch.cat([load_dataset(data, "human_demos").frames.get(keys.PIXELS),
                       load_dataset(data, "human_random").frames.get(keys.PIXELS)])
    robot_ds = load_dataset(data, "robot_random")
    robot = robot_ds.frames.get(keys.PIXELS)
    frames = sum(int(v["frames"]) for v in data.values() if isinstance(v, dict))
    rows: dict[str, dict] = {"collect": {"count": 1, "unit_s": float(data["wall_time_s"]),
                                         "what": f"collection of {frames} frames (its own "
                                                 f"recorded wall time)"}}

    # CycleGAN
    full = resolve_config(to_plain(cfg.translator)) if cfg.translator.name == "cyclegan" else None
    if full is not None:
        torch.manual_seed(0)
        trainer = CycleGANTrainer(build_cyclegan(full["build"]), full["train"],
                                  torch.device(cfg.device))
        bs = int(full["train"]["batch_size"])
        per_epoch = full["train"]["steps_per_epoch"] or math.ceil(max(len(human), len(robot)) / bs)

        def gan_step() -> None:
            ix = torch.randint(len(human), (bs,))
            iy = torch.randint(len(robot), (bs,))
            trainer.step(trainer.batch(human, ix), trainer.batch(robot, iy))

        rows["cyclegan"] = {"count": int(full["train"]["epochs"]) * int(per_epoch),
                            "unit_s": timed(gan_step, args.steps),
                            "what": f"steps (batch {bs})"}

    # world model: its own training loop (pictures off), the slope between two lengths
    model = build_world_model(cfg)
    wm_train = to_plain(cfg.world_model.train)
    B, T = int(wm_train["batch_size"]), int(wm_train["seq_len"])

    def wm_run(steps: int) -> float:
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            train_world_model(model, robot_ds, {**wm_train, "steps": steps, "pictures": False,
                                                "resume": False}, out)
            return time.perf_counter() - t0

    wm_run(2)  # warm-up
    wm_unit = (wm_run(2 + args.steps) - wm_run(2)) / args.steps
    rows["world_model"] = {"count": int(wm_train["steps"]), "unit_s": wm_unit,
                           "what": f"steps (batch {B} x {T})"}
    model.eval()

    # classifiers: one whole fit (pool encoding included), and its per-step cost
    instructions = robot[torch.randperm(len(robot))[:30]]
    clf_steps = int(cfg.classifier.train.steps)

    def fit(steps: int) -> float:
        classifiers = build_classifiers(cfg)
        for stage in range(1, int(cfg.task.num_stages) + 1):
            classifiers.add_positives(stage, instructions)
        t0 = time.perf_counter()
        classifiers.fit(encode=lambda px: encode(model, px), steps=steps, negatives_pool=robot)
        return time.perf_counter() - t0

    short, whole = fit(max(1, clf_steps // 10)), fit(clf_steps)
    clf_step = max(0.0, (whole - short) / (clf_steps - max(1, clf_steps // 10)))
    rows["classifiers"] = {"count": 1, "unit_s": whole, "what": f"fit of {clf_steps} steps"}

    # Algorithm 1 and the evaluation: CEM plans (with a classifier reward) + simulator steps
    from avid_rl.envs.avid_env import make_env
    from avid_rl.learning.stagewise import log_prob_reward
    from avid_rl.runs.components import SimRobot

    classifiers = build_classifiers(cfg)
    planner = build_planner(cfg, model)
    reward = log_prob_reward(classifiers, 1)
    env = SimRobot(make_env(cfg, "robot", seed=20_000))
    px, _ = env.reset(seed=20_000)
    z = encode(model, torch.as_tensor(px)[None])
    plan_s = timed(lambda: planner.plan(z, reward), args.steps)
    step_s = timed(lambda: env.step(torch.tensor([0.1, 0.0, 0.0, -1.0])), 20)
    algo = algorithm_cfg(cfg)
    images = algo.budget.images or 0
    retrains = images / (algo.K * algo.attempt_steps * algo.retrain.every)
    pool = robot[:algo.retrain.pool_size]
    pool_s = timed(lambda: encode(model, pool), 1)  # the negatives pool, encoded each time
    retrain_s = (algo.retrain.model_steps * wm_unit + algo.retrain.classifier_steps * clf_step
                 + pool_s)
    rows["online_plans"] = {"count": images, "unit_s": plan_s + step_s,
                            "what": f"online images (plan {plan_s * 1e3:.0f} ms + sim "
                                    f"{step_s * 1e3:.0f} ms)"}
    rows["online_retrains"] = {"count": round(retrains, 1), "unit_s": retrain_s,
                               "what": f"retrainings ({algo.retrain.model_steps} model + "
                                       f"{algo.retrain.classifier_steps} classifier steps)"}
    eval_steps = algo.eval.trials * int(cfg.task.num_stages) * algo.K * algo.attempt_steps
    rows["evaluation"] = {"count": eval_steps, "unit_s": plan_s + step_s,
                          "what": f"steps at most ({algo.eval.trials} trials)"}

    total = 0.0
    print(f"preset={args.preset} task={cfg.task.name} {' '.join(args.overrides)} "
          f"({threads} threads); unit costs timed in {time.monotonic() - t_start:.0f} s")
    print("| phase | count | unit cost (s) | estimate |\n|---|---|---|---|")
    for name, row in rows.items():
        row["estimate_s"] = row["count"] * row["unit_s"]
        total += row["estimate_s"]
        print(f"| {name} | {row['count']} {row['what']} | {row['unit_s']:.3g} | "
              f"{fmt(row['estimate_s'])} |")
    print(f"| **total** | | | **{fmt(total)}** |")
    out = Path("outputs/bench") / f"preset_cost_{args.preset}_{cfg.task.name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"preset": args.preset, "task": cfg.task.name,
                               "overrides": args.overrides, "threads": threads,
                               "phases": rows, "total_s": total}, indent=2))
    print(f"wrote {out}. Rerun: MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python "
          f"benchmarks/bench_preset_cost.py --preset {args.preset} [-- overrides]")


if __name__ == "__main__":
    main()
