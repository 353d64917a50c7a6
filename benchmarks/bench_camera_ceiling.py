"""Can one 64x64 camera tell ``reach``'s stage 1 apart from a near miss? The pixel ceiling
per view angle.

Run: MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_camera_ceiling.py
     [--pitches 50 30 70] [--frames 4000] [--steps 1500] [--strip outputs/bench/camera_ceiling.png]
     [--latent [--classifier] [--mpc N --mpc-reward point|from_above|classifier]
      -- HYDRA_OVERRIDES]

AVID's reward is a classifier on what the camera shows, so a stage no classifier on pixels
can tell from its near misses is out of every AVID variant's reach. For each camera pitch
(``task.sim.camera_pitch``: the task's framing swung about its target, same distance and
field of view; the lab's is 50 deg) this bench

* renders ``--frames`` robot frames with the open gripper placed kinematically (IK, no
  stepping) near the upright cup: x offset within +-2.5 cm (the fingers clear the cup),
  y within +-6 cm, tcp height 0-14 cm above the cup's bottom; half the frames satisfy the
  predicate (tcp within 2 cm of the cup's axis and 3-8 cm up), half are near misses;
* trains the world model's conv encoder (the architecture AVID's latent comes from)
  *supervised* on them for ``--steps`` steps to predict the tcp's offset from the cup and
  the predicate, and reports on held-out frames the offset's RMSE per axis (cm) and the
  predicate's balanced accuracy, precision and recall at p = 0.5.

With ``--latent`` it asks the same of AVID's latent instead: the world model of the main
job's config (``preset=quick`` + the overrides, e.g. ``task=reach +task.sim.cup_spread=0.3``;
trained, or taken from the phase cache) encodes the probe frames, and an MLP probe on 80 %
of them predicts the offset and the predicate (regressed, thresholded at 0.5). The pitch is
the config's.

``--mpc N`` (with ``--latent``) then plans on the sharpest reward this latent can give:
an MLP probe trained on the probe frames *and* the random robot frames reads the tcp's
offset from the cup out of z, and the config's latent CEM maximises
``-|offset(z) - (0, 0, 5.5 cm)|`` (the window's centre) from N tuning starts. If that
reaches the stage, the world model and planner are precise enough and what AVID lacks is a
reward as sharp near the goal; if not, they are the limit.

``--classifier`` (with ``--latent``) scores AVID's own reward on the same frames: the
config's C_1 (the classifiers phase: instruction images, soft approach labels, the random
robot frames as negatives) gives each probe frame C_1(z); the bench reports its ROC AUC
(inside vs near miss), how many insides and near misses clear alpha, and the rank
correlation of log C_1 with the distance to the window's centre (is AVID's reward a
distance near the goal, as the sharp probe reward is?). ``--mpc N --mpc-reward classifier``
then plans on log C_1 from the same starts: the sharp reward's count minus this one is
what the classifier costs before Algorithm 1's online loop.

Simulator state is used only to build and label this probe set and the privileged MPC
reward; nothing here feeds AVID.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import avid_rl  # noqa: F401  (torch before dm_control)

OFFSET_LOW = np.array([-0.025, -0.06, 0.0])
OFFSET_HIGH = np.array([0.025, 0.06, 0.14])


def sample_offset(rng: np.random.Generator, inside: bool) -> np.ndarray:
    """A tcp offset from the cup's bottom centre: inside reach's stage-1 window or not."""
    from avid_rl.sim.tasks.reach import AT_CUP_HEIGHT, AT_CUP_RADIUS

    while True:
        off = rng.uniform(OFFSET_LOW, OFFSET_HIGH)
        hit = (np.hypot(off[0], off[1]) <= AT_CUP_RADIUS
               and AT_CUP_HEIGHT[0] <= off[2] <= AT_CUP_HEIGHT[1])
        if hit == inside:
            return off


def render_probe_set(pitch: float, frames: int, seed: int,
                     sim: dict | None = None) -> dict[str, np.ndarray]:
    """Frames near the cup at one camera pitch, with the true offsets and predicate labels."""
    from avid_rl.sim import make_composer_env
    from avid_rl.sim.sawyer import FINGER_OPEN

    sim = {"cup_spread": 0.3, **(sim or {}), "camera_pitch": pitch}
    env = make_composer_env("reach", embodiment="robot",
                            random_state=np.random.RandomState(seed), **sim)
    rng = np.random.default_rng(seed)
    pixels = np.zeros((frames, 64, 64, 3), np.uint8)
    offsets = np.zeros((frames, 3), np.float32)
    labels = np.zeros(frames, np.float32)
    task = env.task
    for i in range(frames):
        if i % 50 == 0:  # a new scene (cup, machine jitter, skin) every 50 frames
            env.reset()
            physics = env.physics
        cup = task.cup.bottom_pos(physics)
        task.embodiment.arm.place_tcp(physics, cup + sample_offset(rng, inside=i % 2 == 0))
        task.embodiment.arm.set_fingers(physics, FINGER_OPEN)
        physics.forward()
        pixels[i] = task.camera.render(physics)
        offsets[i] = task.embodiment.ee_pos(physics) - cup
        labels[i] = float(task.stage_predicates(physics)[0])
    env.close()
    return {"pixels": pixels, "offsets": offsets, "labels": labels}


def scores(pred_offsets: torch.Tensor, offsets: torch.Tensor, logit: torch.Tensor,
           labels: torch.Tensor) -> dict:
    """Offset RMSE per axis (cm) and the predicate's balanced accuracy / precision / recall."""
    rmse_cm = (((pred_offsets - offsets) ** 2).mean(0).sqrt() * 100).tolist()
    yes, truth = logit > 0, labels > 0.5
    tp = float((yes & truth).sum())
    recall = tp / max(float(truth.sum()), 1.0)
    specificity = float((~yes & ~truth).sum()) / max(float((~truth).sum()), 1.0)
    precision = tp / max(float(yes.sum()), 1.0)
    return {"rmse_cm": [round(v, 2) for v in rmse_cm],
            "balanced_accuracy": round(0.5 * (recall + specificity), 3),
            "precision": round(precision, 3), "recall": round(recall, 3)}


def latent_probe(data: dict[str, np.ndarray], encode, steps: int = 2000) -> dict:
    """An MLP probe from AVID's latent of the probe frames (80 % train, 20 % held out)."""
    from bench_latent_probe import fit_probe  # this folder is on sys.path when run as a script

    with torch.no_grad():
        z = torch.cat([encode(p) for p in torch.from_numpy(data["pixels"]).split(256)])
    y = torch.cat([torch.from_numpy(data["offsets"]),
                   torch.from_numpy(data["labels"])[:, None]], 1)
    cut = int(0.8 * len(z))
    probe = fit_probe(z[:cut], y[:cut], steps)
    with torch.no_grad():
        pred = probe(z[cut:])
    return scores(pred[:, :3], y[cut:, :3], pred[:, 3] - 0.5, y[cut:, 3])


def rank_auc(score: torch.Tensor, truth: torch.Tensor) -> float:
    """ROC AUC of ``score`` for bool ``truth`` (the Mann-Whitney statistic, ties halved)."""
    pos, neg = score[truth], score[~truth]
    if not len(pos) or not len(neg):
        return float("nan")
    greater = (pos[:, None] > neg[None, :]).float().mean()
    ties = (pos[:, None] == neg[None, :]).float().mean()
    return float(greater + 0.5 * ties)


def spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    """Rank correlation of two 1-D tensors."""
    ra = a.argsort().argsort().float()
    rb = b.argsort().argsort().float()
    return float(torch.corrcoef(torch.stack([ra, rb]))[0, 1])


Y_BINS_CM = ((-6.0, -2.0), (-2.0, 2.0), (2.0, 6.0))  # in front of / at / behind the cup's axis
Z_BINS_CM = ((0.0, 3.0), (3.0, 8.0), (8.0, 14.0))  # below / in / above the window


def c_grid(data: dict[str, np.ndarray], c: torch.Tensor) -> list[list[float]]:
    """Median C_1 of the probe frames within 1.5 cm of the cup's axis in x, per (tcp height
    band, y band): where the classifier is high besides the window (the middle cell)."""
    off = torch.from_numpy(data["offsets"]) * 100
    central = off[:, 0].abs() < 1.5
    grid = []
    for zlo, zhi in Z_BINS_CM:
        row = []
        for ylo, yhi in Y_BINS_CM:
            m = central & (off[:, 1] >= ylo) & (off[:, 1] < yhi) & (off[:, 2] >= zlo) \
                & (off[:, 2] < zhi)
            row.append(round(float(c[m].median()), 2) if bool(m.any()) else float("nan"))
        grid.append(row)
    return grid


def print_grid(grid: list[list[float]]) -> None:
    print("median C_1 by tcp height (rows) and y offset from the cup's axis (columns, + is "
          "away from the camera), |x| < 1.5 cm:\n| height above the cup's bottom | "
          + " | ".join(f"y {lo:+.0f}..{hi:+.0f} cm" for lo, hi in Y_BINS_CM)
          + " |\n|---|---|---|---|")
    for (zlo, zhi), row in zip(Z_BINS_CM, grid, strict=True):
        print(f"| {zlo:.0f}-{zhi:.0f} cm | " + " | ".join(f"{v:.2f}" for v in row) + " |")


def classifier_scores(data: dict[str, np.ndarray], encode, classifiers, alpha: float) -> dict:
    """AVID's C_1 on the probe frames: AUC, insides / near misses above alpha, and the rank
    correlation of log C_1 with minus the distance to the window's centre."""
    with torch.no_grad():
        z = torch.cat([encode(p) for p in torch.from_numpy(data["pixels"]).split(256)])
        log_c = classifiers.log_prob(z, 1)
    truth = torch.from_numpy(data["labels"]) > 0.5
    dist = (torch.from_numpy(data["offsets"]) - torch.tensor(WINDOW_CENTRE)).norm(dim=-1)
    above = log_c.exp() > alpha
    return {"grid": c_grid(data, log_c.exp()),
            "auc": round(rank_auc(log_c, truth), 3),
            "inside_above_alpha": round(float(above[truth].float().mean()), 3),
            "near_miss_above_alpha": round(float(above[~truth].float().mean()), 3),
            "spearman_logc_vs_minus_dist": round(spearman(log_c, -dist), 3),
            "median_c_inside": round(float(log_c[truth].exp().median()), 3),
            "median_c_near_miss": round(float(log_c[~truth].exp().median()), 3)}


def demo_profile(collected, encode, classifiers, before: int = 9,
                 after: int = 2) -> dict[int, float]:
    """Median C_1 along the scripted *robot* demos, by steps from each demo's stage-1 frame
    (-k: k steps before it): the slope a planner coming from above has to follow."""
    from avid_rl import keys
    from avid_rl.runs.phases import load_dataset

    frames = load_dataset(collected, "robot_demos").frames
    ins, ep, px = frames.get(keys.INSTRUCTION), frames.get(keys.EPISODE), frames.get(keys.PIXELS)
    values: dict[int, list[float]] = {}
    with torch.no_grad():
        for e in torch.unique(ep).tolist():
            idx = (ep == e).nonzero().flatten()
            hit = (ins[idx] == 1).nonzero().flatten()
            if not len(hit):
                continue
            c = classifiers.prob(encode(px[idx]), 1)
            for k in range(-before, after + 1):
                if 0 <= int(hit[0]) + k < len(idx):
                    values.setdefault(k, []).append(float(c[int(hit[0]) + k]))
    return {k: round(float(np.median(v)), 2) for k, v in sorted(values.items())}


def load_run(run_dir: str, model, classifiers):
    """Copies of ``model`` and ``classifiers`` with a main-job run's trained state (its
    ``train/checkpoint.pt``: after Algorithm 1's online feedback and retraining)."""
    import copy
    from pathlib import Path

    from avid_rl.learning.stagewise import load_trained

    model, classifiers = copy.deepcopy(model), copy.deepcopy(classifiers)
    load_trained(Path(run_dir) / "train", model, classifiers)
    return model, classifiers


def replayed_refits(before, after, encode, fits: int, steps: int, restart_steps: int):
    """The pre-feedback C_1 refit, offline, on what a run ended with (its positives, its
    labelled negatives, its last negatives pool), in the ways Algorithm 1 could refit it:
    one fine-tune of ``steps``, ``fits`` fine-tunes with and without the run's new labels,
    and ``fits`` restarts from fresh heads (as that many retrainings would draw them).
    Splits the labels from the step count."""
    import copy

    def refit(with_labels: bool, n: int, n_steps: int, restart: bool = False):
        c = copy.deepcopy(before)
        if with_labels:
            c.set_extra_state(copy.deepcopy(after.get_extra_state()))
        else:
            c.set_background(after.background)
        for _ in range(n):
            c.fit(encode=encode, steps=n_steps, stages=[1], restart=restart)
        return c

    return [(f"the run's labels, 1 fine-tune x {steps} steps", refit(True, 1, steps)),
            (f"the run's labels, {fits} fine-tunes x {steps}", refit(True, fits, steps)),
            (f"no new labels, {fits} fine-tunes x {steps}", refit(False, fits, steps)),
            (f"the run's labels, {fits} restarts x {restart_steps}",
             refit(True, fits, restart_steps, restart=True))]


def with_near_goal_labels(classifiers, data: dict[str, np.ndarray], n: int, encode,
                          steps: int):
    """A copy of AVID's classifiers whose C_1 is refit with ``n`` labelled probe frames
    added (insides as positives, near misses as negatives): what ``n`` key presses near
    the goal would give it, if every one landed there."""
    import copy

    c = copy.deepcopy(classifiers)
    px = torch.from_numpy(data["pixels"][:n])
    inside = torch.from_numpy(data["labels"][:n]) > 0.5
    if bool(inside.any()):
        c.add_positives(1, px[inside])
    if bool((~inside).any()):
        c.add_negatives(1, px[~inside])
    c.fit(encode=encode, steps=steps, stages=[1])
    return c


WINDOW_CENTRE = (0.0, 0.0, 0.055)  # reach's stage 1: on the cup's axis, 5.5 cm up
CLEAR_HEIGHT = 0.11  # tcp height (above the cup's bottom) at which the fingers clear its rim


def sharp_reward_mpc(cfg, data: dict[str, np.ndarray], model, collected, starts: int,
                     steps: int, shape: str = "point", classifiers=None) -> dict:
    """Latent CEM on -|offset(z) - window centre| (a privileged, near-goal-sharp reward);
    ``shape="from_above"`` adds rung 1's clearance term: below the cup's rim, being off
    its axis costs twice the height missing, so the plan comes down from above;
    ``shape="classifier"`` plans on AVID's own log C_1 (``classifiers``) instead."""
    stop = None
    if shape == "classifier":
        def reward(latents: torch.Tensor) -> torch.Tensor:
            flat = latents.reshape(-1, latents.shape[-1])
            return classifiers.log_prob(flat, 1).reshape(latents.shape[:-1])

        if cfg.algorithm.stop_on_threshold:
            def stop(z: torch.Tensor) -> bool:
                return float(classifiers.prob(z, 1).reshape(-1)[0]) > float(cfg.algorithm.alpha)
    else:
        reward = sharp_probe_reward(data, model, collected, shape)
    return run_mpc(cfg, model, reward, starts, steps, stop)


def sharp_probe_reward(data: dict[str, np.ndarray], model, collected, shape: str):
    """The privileged reward: an MLP probe reads the tcp's offset from the cup out of z."""
    from bench_latent_probe import fit_probe

    from avid_rl import keys
    from avid_rl.runs.phases import load_dataset

    robot = load_dataset(collected, "robot_random").frames.to_tensordict()
    with torch.no_grad():
        z = torch.cat([model.encode(p) for p in torch.cat(
            [torch.from_numpy(data["pixels"]), robot.get(keys.PIXELS)]).split(256)])
    offsets = torch.cat([torch.from_numpy(data["offsets"]),
                         (robot.get((keys.STATE, "ee_pos"))
                          - robot.get((keys.STATE, "cup_pos"))).float()])
    probe = fit_probe(z, offsets)
    centre = torch.tensor(WINDOW_CENTRE)

    def reward(latents: torch.Tensor) -> torch.Tensor:
        off = probe(latents)
        r = -(off - centre).norm(dim=-1)
        if shape == "from_above":
            off_axis = off[..., :2].norm(dim=-1) > 0.015
            r = r - 2.0 * off_axis * (CLEAR_HEIGHT - off[..., 2]).clamp_min(0.0)
        return r

    return reward


def run_mpc(cfg, model, reward, starts: int, steps: int, stop=None) -> dict:
    """The config's latent CEM on ``reward`` from ``starts`` tuning starts, grip as configured.

    ``stop`` (latent [1, D] -> bool), checked before each step, ends a run early as the
    evaluation's ``stop_on_threshold`` does (C_1 > alpha). Each run reports whether the
    predicate held at any step and whether it holds when the run ends: the evaluation's
    rule, under which a stage counts only if it holds when the policy leaves it."""
    from bench_latent_probe import TUNING_SEED

    from avid_rl.envs.avid_env import make_env
    from avid_rl.runs.components import SimRobot, build_planner

    centre = torch.tensor(WINDOW_CENTRE)
    env = SimRobot(make_env(cfg, "robot", setting="default", seed=int(cfg.seed) + 1))
    planner = build_planner(cfg, model.world_model)
    runs = []
    for i in range(starts):
        px, st = env.reset(seed=TUNING_SEED + i)
        planner.reset()
        hit, closest, unrecoverable, stopped = -1, 9.0, False, -1
        for t in range(steps):
            with torch.no_grad():
                z = model.encode(torch.as_tensor(px)[None])
                if stop is not None and bool(stop(z)):
                    stopped = t
                    break
                a = torch.as_tensor(planner.plan(z, reward)).reshape(-1)
            px, st = env.step(a.clamp(-1, 1))
            closest = min(closest, float((st["ee_pos"] - st["cup_pos"] - centre).norm()))
            unrecoverable |= bool(st["unrecoverable"])
            if hit < 0 and bool(st["predicates"][0]):
                hit = t + 1
            if unrecoverable:
                break
        final = (st["ee_pos"] - st["cup_pos"]).tolist()
        runs.append({"reached_step": hit, "closest_m": round(closest, 3),
                     "final_offset_cm": [round(100 * v, 1) for v in final],
                     "unrecoverable": unrecoverable, "stopped_step": stopped,
                     "holds_at_end": bool(st["predicates"][0]) and not unrecoverable})
    return {"starts": starts, "steps": steps,
            "reached": sum(r["reached_step"] > 0 for r in runs),
            "holds_at_end": sum(r["holds_at_end"] for r in runs),
            "stopped": sum(r["stopped_step"] >= 0 for r in runs),
            "median_closest_m": float(np.median([r["closest_m"] for r in runs])),
            "median_final_offset_cm": np.median([r["final_offset_cm"] for r in runs],
                                                axis=0).round(1).tolist(),
            "unrecoverable": sum(r["unrecoverable"] for r in runs), "runs": runs}


def supervised_ceiling(data: dict[str, np.ndarray], steps: int, seed: int = 0) -> dict:
    """Train the conv encoder on 80 % of the frames; held-out offset RMSE and predicate scores."""
    from avid_rl.world_model.model import ConvEncoder

    torch.manual_seed(seed)
    g = torch.Generator().manual_seed(seed)
    px = torch.from_numpy(data["pixels"])
    y = torch.from_numpy(data["offsets"])
    lab = torch.from_numpy(data["labels"])
    cut = int(0.8 * len(px))
    ym, ys = y[:cut].mean(0), y[:cut].std(0) + 1e-6
    net = ConvEncoder(4, px.shape[1], 32, 1e-3)  # 3 offsets + the predicate's logit
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in range(steps):
        i = torch.randint(0, cut, (64,), generator=g)
        out = net(px[i])[0]
        loss = (((out[:, :3] - (y[i] - ym) / ys) ** 2).mean()
                + torch.nn.functional.binary_cross_entropy_with_logits(out[:, 3], lab[i]))
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        out = torch.cat([net(p)[0] for p in px[cut:].split(256)])
    return scores(out[:, :3] * ys + ym, y[cut:], out[:, 3], lab[cut:])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--pitches", type=float, nargs="+", default=[50.0, 30.0, 70.0])
    p.add_argument("--frames", type=int, default=4000)
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--seed", type=int, default=20000)
    p.add_argument("--strip", default="outputs/bench/camera_ceiling.png",
                   help="a PNG with 6 probe frames per pitch (rows), half of them inside")
    p.add_argument("--latent", action="store_true",
                   help="probe the latent of the config's world model instead of training "
                        "the conv encoder")
    p.add_argument("--mpc", type=int, default=0, metavar="STARTS",
                   help="with --latent: latent MPC on the probe's sharp reward from STARTS "
                        "tuning starts")
    p.add_argument("--mpc-steps", type=int, default=30)
    p.add_argument("--mpc-reward", default="point",
                   choices=["point", "from_above", "classifier"],
                   help="the distance to the window's centre, that plus a clearance term, "
                        "or AVID's log C_1 (needs --classifier)")
    p.add_argument("--classifier", action="store_true",
                   help="with --latent: score the config's C_1 on the probe frames")
    p.add_argument("--after", metavar="RUN_DIR",
                   help="with --classifier: also score the model and classifiers a main-job "
                        "run of the same config ended with (RUN_DIR/train/checkpoint.pt)")
    p.add_argument("--refits", type=int, default=0, metavar="N",
                   help="with --after: also refit the pre-feedback C_1 offline on the run's "
                        "final training set, N fine-tunes of retrain.classifier_steps with "
                        "and without its labels, and N restarts of classifier.train.steps")
    p.add_argument("--labels", type=int, nargs="+", default=[], metavar="N",
                   help="with --classifier: refit C_1 with N labelled probe frames (of the "
                        "first 80 %%) added and score it on the held-out 20 %% (and plan "
                        "on it with --mpc-reward classifier)")
    p.add_argument("overrides", nargs="*", help="with --latent: Hydra overrides (after --)")
    args = p.parse_args()
    from avid_rl.threads import configure_threads

    if (args.mpc or args.classifier) and not args.latent:
        raise SystemExit("--mpc and --classifier work on the config's latent: add --latent")
    if args.mpc_reward == "classifier" and not args.classifier:
        raise SystemExit("--mpc-reward classifier plans on C_1: add --classifier")
    if (args.labels or args.after) and not args.classifier:
        raise SystemExit("--labels and --after score AVID's C_1: add --classifier")
    if args.refits and not args.after:
        raise SystemExit("--refits replays a run's refits: add --after RUN_DIR")
    if any(n < 1 or n > 0.8 * args.frames for n in args.labels):
        raise SystemExit(f"--labels must be in 1..{int(0.8 * args.frames)} (80 % of --frames)")
    encode, sim, classifiers = None, None, None
    if args.latent:
        from pathlib import Path

        from hydra import compose, initialize_config_dir

        from avid_rl import config_dir
        from avid_rl.runs.components import LatentModel, to_plain
        from avid_rl.runs.phases import collect_phase, world_model_phase
        from avid_rl.sim.arena import CAMERA_FRAMINGS, framing_pitch
        from avid_rl.world_model.train import load_world_model

        with initialize_config_dir(config_dir(), version_base="1.3"):
            cfg = compose("config", overrides=["preset=quick", *args.overrides])
        if cfg.task.name != "reach":
            raise SystemExit(f"--latent probes reach's stage 1; the config's task is "
                             f"{cfg.task.name!r} (add task=reach)")
        configure_threads(cfg.get("threads"))
        _, collected = collect_phase(cfg)
        classifiers = None
        if args.classifier:
            from avid_rl.runs.phases import trained_components

            _, _, world_model, classifiers = trained_components(cfg)
        else:
            world_model = load_world_model(world_model_phase(cfg, collected)["model"])
        model = LatentModel(world_model, to_plain(cfg.world_model.train),
                            Path("outputs/bench/unused"))
        encode = model.encode
        sim = {k: v for k, v in dict(cfg.task.sim or {}).items() if k != "camera_pitch"}
        args.pitches = [float(cfg.task.sim.get("camera_pitch")
                              or framing_pitch(CAMERA_FRAMINGS["reach"]))]
    else:
        configure_threads()
    rows, strips = [], []
    for pitch in args.pitches:
        t0 = time.perf_counter()
        data = render_probe_set(pitch, args.frames, args.seed, sim)
        t1 = time.perf_counter()
        res = (latent_probe(data, encode) if args.latent
               else supervised_ceiling(data, args.steps))
        rows.append((pitch, res))
        if classifiers is not None:
            trained = [("before feedback", model, classifiers)]
            if args.after:
                trained.append((f"after {args.after}", *load_run(args.after, model,
                                                                  classifiers)))
            if args.refits:
                end_model, end_classifiers = trained[-1][1:]
                trained += [(f"refit offline: {what}", end_model, c) for what, c in
                            replayed_refits(classifiers, end_classifiers, end_model.encode,
                                            args.refits,
                                            int(cfg.algorithm.retrain.classifier_steps),
                                            int(cfg.classifier.train.steps))]
            for what, m, c in trained:
                cs = classifier_scores(data, m.encode, c, float(cfg.algorithm.alpha))
                grid = cs.pop("grid")
                print(f"AVID's C_1 ({what}) on the probe frames: {cs}", flush=True)
                print_grid(grid)
                print(f"AVID's C_1 ({what}) along the scripted robot demos, median by steps "
                      f"from the stage-1 frame: {demo_profile(collected, m.encode, c)}",
                      flush=True)
        strips.append(np.concatenate(list(data["pixels"][:6]), axis=1))
        print(f"pitch {pitch:4.0f} deg: offset RMSE x/y/z {res['rmse_cm']} cm, predicate "
              f"balanced accuracy {res['balanced_accuracy']} (precision {res['precision']}, "
              f"recall {res['recall']}); render {t1 - t0:.0f} s, "
              f"{'latent probe' if args.latent else 'train'} "
              f"{time.perf_counter() - t1:.0f} s", flush=True)
    runs = [("", classifiers)]
    if args.labels:
        cut = int(0.8 * len(data["pixels"]))
        held = {k: v[cut:] for k, v in data.items()}
        alpha = float(cfg.algorithm.alpha)
        runs = []
        for n in [0, *args.labels]:
            c = classifiers if n == 0 else with_near_goal_labels(
                classifiers, data, n, encode, int(cfg.classifier.train.steps))
            cs = classifier_scores(held, encode, c, alpha)
            grid = cs.pop("grid")
            print(f"C_1 with {n} near-goal labels, held-out probe frames: {cs}", flush=True)
            print_grid(grid)
            runs.append((f" ({n} near-goal labels)", c))
    for what, c in runs if args.mpc else []:
        mpc = sharp_reward_mpc(cfg, data, model, collected, args.mpc, args.mpc_steps,
                               args.mpc_reward, c)
        print(f"latent MPC on the {args.mpc_reward} reward{what} "
              f"({mpc['starts']} starts, {mpc['steps']} "
              f"steps): reached stage 1 in {mpc['reached']}, holds at the end in "
              f"{mpc['holds_at_end']} (stopped on C_1 > alpha: {mpc['stopped']}), median "
              f"closest to the window centre {mpc['median_closest_m']:.3f} m, median final "
              f"tcp - cup offset x/y/z {mpc['median_final_offset_cm']} cm (window: 0, 0, "
              f"3-8), unrecoverable {mpc['unrecoverable']}",
              flush=True)
        if args.mpc_reward != "classifier":
            break
    print("\n| camera pitch (deg down) | tcp-cup RMSE x / y / z (cm) | at_cup balanced accuracy "
          "| precision | recall |\n|---|---|---|---|---|")
    for pitch, r in rows:
        print(f"| {pitch:.0f} | {' / '.join(f'{v:.1f}' for v in r['rmse_cm'])} | "
              f"{r['balanced_accuracy']:.2f} | {r['precision']:.2f} | {r['recall']:.2f} |")
    if args.strip:
        from pathlib import Path

        import imageio.v3 as iio

        Path(args.strip).parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(args.strip, np.concatenate(strips, axis=0).repeat(3, 0).repeat(3, 1))
        print(f"probe frames (rows: pitches {args.pitches}; columns alternate inside / near "
              f"miss): {args.strip}")
    rerun = "MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_camera_ceiling.py "
    if args.latent:
        mpc_args = f" --mpc {args.mpc} --mpc-reward {args.mpc_reward}" if args.mpc else ""
        mpc_args += " --classifier" if args.classifier else ""
        mpc_args += f" --labels {' '.join(map(str, args.labels))}" if args.labels else ""
        mpc_args += f" --after {args.after}" if args.after else ""
        mpc_args += f" --refits {args.refits}" if args.refits else ""
        rerun += f"--frames {args.frames} --latent{mpc_args} -- {' '.join(args.overrides)}"
    else:
        rerun += (f"--pitches {' '.join(f'{v:g}' for v in args.pitches)} --frames {args.frames} "
                  f"--steps {args.steps}")
    print("rerun:", rerun)


if __name__ == "__main__":
    main()
