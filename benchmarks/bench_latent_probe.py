"""What AVID's latent holds, and whether latent MPC on a classifier reward finds the goal.

Diagnostics behind the ladder's rung 2 (docs/diagnose.md), on the main job's cached
collect and world-model phases for the given overrides (run the main job or
``job=diagnose`` first, or let this train them). Everything reads the simulator's state:
it is a diagnostic, never AVID's reward. Starts come from the *tuning* seeds 20000+,
never from the evaluation seeds.

1. **Probe**: an MLP from the latent to privileged quantities (end-effector position, cup
   position, finger closure, "cup grasped"), trained on the robot frames and scored by
   R^2 on held-out episodes. R^2 ~ 0 means the latent does not record that quantity.
2. **Landscape**: from each start, 27 constant actions (every dx, dy, dz in {-1, 0, 1},
   gripper open) held for ``--k`` steps. For each, the true outcome (-|tcp - cup| after k
   steps, from the simulator), log C_1 of the *true* final frame and log C_1 of the world
   model's open-loop prediction. Spearman correlations per start (mean), and the rank the
   true best action gets under each score (0 = ranked first).
3. **MPC**: the configured latent CEM with ``log C_goal`` of privileged classifiers (trained
   on the simulator's stage labels; ``--reward instructions``: AVID's own classifiers before
   any feedback, the cached classifiers phase) for ``--steps`` steps from ``--starts`` starts of
   ``--setting``: how often goal stage ``--goal``'s predicate is reached, the closest the
   gripper gets to the cup (and to the goal's point, where one is defined), how often the
   cup is held; with ``--trace`` the path and C. ``--reward action_embedding`` plans on
   the distance to the instruction images in an embedding g learned from the robot's own
   actions (g(z_{t+1}) - g(z_t) ~ a_t), no classifier and no simulator state.
4. **Slope** (needs no simulation): over the held-out robot frames (random data and
   scripted demos), the Spearman correlation of ``log C_goal`` with ``-|tcp - goal point|``,
   on all frames and on those within 15 cm of the point, and the median ``log C_goal`` per
   distance band: whether the reward says "closer" before the goal is reached.
5. **Steer**: the same CEM on the densest reward the latent can give, -|probe(z) - goal
   point| with the tcp probe (privileged), against the random planner: whether the world
   model can be steered to a point at all, apart from any classifier.

Usage (figures in docs/diagnose.md):

    PYTHONPATH=. .venv/bin/python benchmarks/bench_latent_probe.py            # quick, coffee
    PYTHONPATH=. .venv/bin/python benchmarks/bench_latent_probe.py --goal 2 --setting cup_in_gripper
    PYTHONPATH=. .venv/bin/python benchmarks/bench_latent_probe.py -- world_model.train.steps=5000
    PYTHONPATH=. .venv/bin/python benchmarks/bench_latent_probe.py --pixel-probe-steps 1500 \
        --skip landscape mpc steer
    PYTHONPATH=. .venv/bin/python benchmarks/bench_latent_probe.py --reward instructions \
        --skip probe steer -- task=reach translator=oracle
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np
import torch

import avid_rl  # noqa: F401  (torch before dm_control)

TUNING_SEED = 20_000


def spearman(a: torch.Tensor, b: torch.Tensor) -> float:
    ra, rb = a.argsort().argsort().float(), b.argsort().argsort().float()
    return float(torch.corrcoef(torch.stack([ra, rb]))[0, 1])


def fit_probe(z_train, y_train, steps: int = 2000, seed: int = 0):
    """An MLP probe latent -> y (inputs and targets standardised), as a callable."""
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    zm, zs = z_train.mean(0), z_train.std(0) + 1e-6
    ym, ys = y_train.mean(0), y_train.std(0) + 1e-6
    net = torch.nn.Sequential(torch.nn.Linear(z_train.shape[1], 256), torch.nn.ReLU(),
                              torch.nn.Linear(256, 256), torch.nn.ReLU(),
                              torch.nn.Linear(256, y_train.shape[1]))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in range(steps):
        i = torch.randint(0, len(z_train), (256,), generator=g)
        loss = ((net((z_train[i] - zm) / zs) - (y_train[i] - ym) / ys) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.requires_grad_(False)
    return lambda z: net((z - zm) / zs) * ys + ym


def r2_score(pred: torch.Tensor, y: torch.Tensor) -> list[float]:
    """R^2 of predictions ``pred`` of ``y`` (per output column)."""
    res = ((pred - y) ** 2).sum(0) / ((y - y.mean(0)) ** 2).sum(0).clamp_min(1e-12)
    return [round(1.0 - float(r), 3) for r in res]


def probe_r2(z_train, y_train, z_held, y_held, steps: int = 2000, seed: int = 0) -> list[float]:
    """Held-out R^2 of an MLP probe latent -> y (per output column)."""
    probe = fit_probe(z_train, y_train, steps, seed)
    with torch.no_grad():
        return r2_score(probe(z_held), y_held)


def goal_point(state: dict, name: str) -> torch.Tensor:
    """Where the tcp should be for a goal: 5.5 cm above the cup's bottom (coffee's grasp pose,
    reach's stage 1) or 2 cm above the button (the above-button stages)."""
    if name == "cup":
        return state["cup_pos"].float() + torch.tensor([0.0, 0.0, 0.055])
    return state["button_top"].float() + torch.tensor([0.0, 0.0, 0.02])


# which goal point each (task, stage) has, for the "closest to the goal" figures
GOAL_POINTS = {("reach", 1): "cup", ("reach", 2): "button", ("coffee", 1): "cup",
               ("coffee", 3): "button"}


def action_embedding(z: torch.Tensor, actions: torch.Tensor, episode: torch.Tensor,
                     steps: int = 3000, seed: int = 0):
    """g(z) with g(z_{t+1}) - g(z_t) ~ a_t[:3] on the robot's own random data: the actions
    are end-effector velocities, so g is a position read-out learned without the
    simulator's state (``main`` prints how linearly g holds the tcp, as a diagnostic)."""
    torch.manual_seed(seed)
    zm, zs = z.mean(0), z.std(0) + 1e-6
    zn = (z - zm) / zs
    idx = torch.nonzero(episode[1:] == episode[:-1]).squeeze(-1)
    net = torch.nn.Sequential(torch.nn.Linear(z.shape[1], 256), torch.nn.ReLU(),
                              torch.nn.Linear(256, 256), torch.nn.ReLU(), torch.nn.Linear(256, 3))
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in range(steps):
        i = idx[torch.randint(len(idx), (512,))]
        loss = ((net(zn[i + 1]) - net(zn[i]) - actions[i, :3]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.requires_grad_(False)
    return lambda latent: net((latent - zm) / zs)


def fit_pixel_probe(px_train, y_train, steps: int, channels: int, seed: int = 0):
    """The world model's conv encoder trained *supervised* on pixels -> y, as a callable on
    uint8 pixels: what this architecture can read from the frames when asked."""
    from avid_rl.world_model.model import ConvEncoder

    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    ym, ys = y_train.mean(0), y_train.std(0) + 1e-6
    net = ConvEncoder(y_train.shape[1], px_train.shape[1], channels, 1e-3)
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in range(steps):
        i = torch.randint(0, len(px_train), (64,), generator=g)
        loss = ((net(px_train[i])[0] - (y_train[i] - ym) / ys) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.requires_grad_(False)

    def read(px: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return torch.cat([net(p)[0] for p in px.split(256)]) * ys + ym

    return read


def pixel_probe_r2(px_train, y_train, px_held, y_held, steps: int, channels: int,
                   seed: int = 0) -> list[float]:
    """Held-out R^2 of :func:`fit_pixel_probe`: the ceiling for the latent."""
    pred = fit_pixel_probe(px_train, y_train, steps, channels, seed)(px_held)
    res = ((pred - y_held) ** 2).sum(0) / ((y_held - y_held.mean(0)) ** 2).sum(0).clamp_min(1e-12)
    return [round(1.0 - float(r), 3) for r in res]


def plot_slope(dist: torch.Tensor, score: torch.Tensor, bands: list[float], goal: int,
               rho: float, title: str) -> Path:
    """PNG: log C_goal of every held-out frame against its distance to the goal point, with
    the median per distance band (a reward with slope falls from left to right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from avid_rl.files import save_figure

    d_cm, s = dist.numpy() * 100, score.clamp(min=-30).numpy()
    fig, ax = plt.subplots(figsize=(6, 3.4))
    ax.scatter(d_cm, s, s=4, alpha=0.25, color="tab:blue", label="held-out frame")
    edges = [b * 100 for b in bands[:-1]] + [float(d_cm.max())]
    mids, meds = [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        inside = (d_cm >= lo) & (d_cm < hi)
        if inside.any():
            mids.append((lo + hi) / 2)
            meds.append(float(np.median(s[inside])))
    ax.plot(mids, meds, "o-", color="tab:red", label="median per band")
    ax.set_xlabel("tcp distance to the goal point (cm)")
    ax.set_ylabel(f"log C_{goal} (clipped at -30)")
    import textwrap

    ax.set_title("\n".join([*textwrap.wrap(title, 90), f"Spearman with -distance: {rho:.2f}"]),
                 fontsize=7)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path = save_figure(fig, Path("outputs/bench") / f"latent_probe_slope_goal{goal}.png", dpi=90)
    plt.close(fig)
    return path


def write_grip_rows(frames, path: str, per_row: int = 8) -> Path:
    """PNG: robot frames with the fingers open (closure below its median), closed on the cup,
    closed on nothing; evenly spaced through each group. What a grip probe has to read."""
    import imageio.v3 as iio

    from avid_rl import keys

    grip = frames.get((keys.STATE, "grip")).float().reshape(-1)
    grasped = frames.get((keys.STATE, "cup_grasped")).reshape(-1) > 0.5
    closed = grip > grip.median()
    pixels = frames.get(keys.PIXELS).numpy()
    rows = []
    for group in (~closed, closed & grasped, closed & ~grasped):
        idx = torch.nonzero(group).reshape(-1).numpy()
        if len(idx) == 0:
            raise ValueError(f"no frames for one grip row in {path}: the data never grasps?")
        pick = idx[np.linspace(0, len(idx) - 1, per_row).astype(int)]
        rows.append(np.concatenate([pixels[i] for i in pick], 1))
    image = np.concatenate(rows, 0).repeat(3, 0).repeat(3, 1)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, image)
    return Path(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--k", type=int, default=8, help="landscape: steps each action is held")
    parser.add_argument("--starts", type=int, default=10)
    parser.add_argument("--steps", type=int, default=30, help="MPC steps per start")
    parser.add_argument("--goal", type=int, default=1)
    parser.add_argument("--setting", default="default")
    parser.add_argument("--trace", action="store_true")
    parser.add_argument("--reward", default="privileged",
                        choices=["privileged", "instructions", "action_embedding"],
                        help="mpc/landscape: classifiers on the simulator's labels; AVID's own "
                             "before any feedback (instruction images vs random robot frames); "
                             "or (mpc only) the distance to the instruction images in an "
                             "embedding learned from the robot's actions")
    parser.add_argument("--skip", nargs="*", default=[],
                        choices=["probe", "landscape", "slope", "mpc", "steer"])
    parser.add_argument("--steer-to", default="cup", choices=["cup", "button"],
                        help="steer: 5.5 cm above the cup's bottom, or 2 cm above the button")
    parser.add_argument("--pixel-probe-steps", type=int, default=0,
                        help="also train the encoder supervised on pixels for this many steps")
    parser.add_argument("--grip-rows", metavar="PNG", default=None,
                        help="also write 8 robot frames each with the fingers open, closed on "
                             "the cup and closed on nothing (rows), 3x nearest-neighbour")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    args = parser.parse_args()

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir, keys
    from avid_rl.diagnostics.ladder import (
        _robot_frames,
        privileged_classifiers,
        split_by_episode,
    )
    from avid_rl.envs.avid_env import make_env
    from avid_rl.learning.stagewise import log_prob_reward
    from avid_rl.runs.components import LatentModel, SimRobot, build_planner, to_plain
    from avid_rl.runs.phases import collect_phase, load_dataset, world_model_phase
    from avid_rl.threads import configure_threads
    from avid_rl.world_model.train import load_world_model

    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=["preset=quick", *args.overrides])
    configure_threads(cfg.get("threads"))
    t0 = time.monotonic()
    _, data = collect_phase(cfg)
    wm = load_world_model(world_model_phase(cfg, data)["model"])
    model = LatentModel(wm, to_plain(cfg.world_model.train), Path("outputs/bench/unused"))

    def enc(px: torch.Tensor) -> torch.Tensor:
        return torch.cat([model.encode(p) for p in px.split(256)])

    splits = [split_by_episode(f) for f in _robot_frames(data)]
    train = torch.cat([t for t, _ in splits])
    held = torch.cat([h for _, h in splits])
    if args.reward == "privileged":
        clf = privileged_classifiers(cfg, train, model.encode)
    else:
        from avid_rl.runs.phases import load_instructions, trained_components

        summary, _, _, clf = trained_components(cfg)
        instructions = load_instructions(summary["instructions"])
    out: dict = {"overrides": args.overrides, "task": cfg.task.name, "reward": args.reward}
    Path("outputs/bench").mkdir(parents=True, exist_ok=True)

    if "probe" not in args.skip:
        z_tr, z_he = enc(train.get(keys.PIXELS)), enc(held.get(keys.PIXELS))
        probe, targets = {}, {}
        for name in ("ee_pos", "cup_pos", "grip", "cup_grasped"):
            y_tr = train.get((keys.STATE, name)).float().reshape(len(train), -1)
            y_he = held.get((keys.STATE, name)).float().reshape(len(held), -1)
            if name == "cup_pos":  # the cup's height barely varies: xy only
                y_tr, y_he = y_tr[:, :2], y_he[:, :2]
            probe[name] = probe_r2(z_tr, y_tr, z_he, y_he)
            targets[name] = (y_tr, y_he)
        out["probe_r2"] = probe
        print("probe (held-out R^2 of an MLP from the latent):", probe, flush=True)
        if args.pixel_probe_steps > 0:
            names = list(targets)
            widths = [targets[n][0].shape[1] for n in names]
            y_tr = torch.cat([targets[n][0] for n in names], 1)
            y_he = torch.cat([targets[n][1] for n in names], 1)
            r2 = pixel_probe_r2(train.get(keys.PIXELS), y_tr, held.get(keys.PIXELS), y_he,
                                args.pixel_probe_steps, int(cfg.world_model.build.channels))
            cuts = np.cumsum([0, *widths])
            out["pixel_probe_r2"] = {n: r2[a:b] for n, a, b in zip(names, cuts[:-1], cuts[1:],
                                                                  strict=True)}
            print(f"supervised conv encoder on pixels ({args.pixel_probe_steps} steps), held-out "
                  f"R^2:", out["pixel_probe_r2"], flush=True)

    if args.grip_rows:
        print("grip rows:", write_grip_rows(torch.cat([train, held]), args.grip_rows), flush=True)

    point = GOAL_POINTS.get((cfg.task.name, args.goal))
    if "slope" not in args.skip and point is not None and args.reward != "action_embedding":
        with torch.no_grad():
            score = clf.log_prob(enc(held.get(keys.PIXELS)), args.goal)
        dist = (held.get((keys.STATE, "ee_pos")).float()
                - goal_point(held.get(keys.STATE), point)).norm(dim=-1)
        near = dist < 0.15
        bands = [0.0, 0.02, 0.05, 0.10, 0.20, 9.0]
        profile = {f"{lo * 100:.0f}-{hi * 100:.0f}cm" if hi < 9 else f">{lo * 100:.0f}cm":
                   (round(float(score[(dist >= lo) & (dist < hi)].median()), 2),
                    int(((dist >= lo) & (dist < hi)).sum()))
                   for lo, hi in zip(bands[:-1], bands[1:], strict=True)
                   if bool(((dist >= lo) & (dist < hi)).any())}
        out["slope"] = {"spearman_all": round(spearman(score, -dist), 3),
                        "spearman_within_15cm": round(spearman(score[near], -dist[near]), 3),
                        "median_log_c_by_distance": profile}
        print(f"slope of log C_{args.goal} towards the goal point on {len(held)} held-out frames:",
              out["slope"], flush=True)
        png = plot_slope(dist, score, bands, args.goal, out["slope"]["spearman_all"],
                         " ".join(args.overrides) or "quick defaults")
        print(f"slope picture: {png}", flush=True)

    env = SimRobot(make_env(cfg, "robot", setting=args.setting, seed=int(cfg.seed) + 1))
    if "landscape" not in args.skip:
        grid = [torch.tensor([dx, dy, dz, -1.0])
                for dx, dy, dz in itertools.product((-1.0, 0.0, 1.0), repeat=3)]
        acts = torch.stack(grid)[:, None, :].expand(-1, args.k, -1)
        rows = []
        for i in range(args.starts):
            px0, _ = env.reset(seed=TUNING_SEED + i)
            snap = env.snapshot()
            true, finals = [], []
            for a in grid:
                env.restore(snap)
                for _ in range(args.k):
                    px, st = env.step(a)
                true.append(-float((st["ee_pos"] - st["cup_pos"]).norm()))
                finals.append(torch.as_tensor(px))
            true_t = torch.tensor(true)
            real = clf.log_prob(enc(torch.stack(finals)), 1)
            pred_z = wm.open_loop(torch.as_tensor(px0)[None].expand(len(grid), -1, -1, -1), acts)
            pred = clf.log_prob(pred_z[:, -1], 1)
            best = int(true_t.argmax())
            rows.append({"real_vs_true": spearman(real, true_t),
                         "pred_vs_true": spearman(pred, true_t),
                         "pred_vs_real": spearman(pred, real),
                         "best_rank_real": int((real > real[best]).sum()),
                         "best_rank_pred": int((pred > pred[best]).sum())})
        out["landscape"] = {k: round(float(np.mean([r[k] for r in rows])), 2) for k in rows[0]}
        print(f"landscape (k={args.k}, {args.starts} starts):", out["landscape"], flush=True)

    if "mpc" not in args.skip:
        planner = build_planner(cfg, wm)
        reward = log_prob_reward(clf, args.goal)
        if args.reward == "action_embedding":
            robot = load_dataset(data, "robot_random").frames.to_tensordict()
            z_robot = enc(robot.get(keys.PIXELS))
            embed = action_embedding(z_robot, robot.get(keys.ACTION).float(),
                                     robot.get(keys.EPISODE))
            with torch.no_grad():
                goal_embedding = embed(enc(instructions[args.goal])).mean(0)
                g_all = torch.cat([embed(z_robot), torch.ones(len(robot), 1)], 1)
            tcp = robot.get((keys.STATE, "ee_pos")).float()
            fit = g_all @ torch.linalg.lstsq(g_all, tcp).solution
            out["action_embedding_tcp_r2"] = [round(float(v), 3) for v in 1 - (
                (fit - tcp) ** 2).sum(0) / ((tcp - tcp.mean(0)) ** 2).sum(0)]
            print("action embedding: linear tcp R^2 from g (diagnostic only)",
                  out["action_embedding_tcp_r2"], flush=True)

            def reward(latents: torch.Tensor) -> torch.Tensor:
                return -(embed(latents) - goal_embedding).norm(dim=-1)
        runs = []
        for i in range(args.starts):
            px, st = env.reset(seed=TUNING_SEED + i)
            planner.reset()
            dmin, hit, held_any, dgoal = 9.0, -1, False, 9.0
            for t in range(args.steps):
                z = model.encode(torch.as_tensor(px)[None])
                a = planner.plan(z, reward).reshape(-1).clamp(-1, 1)
                px, st = env.step(a)
                d = float((st["ee_pos"] - st["cup_pos"]).norm())
                dmin = min(dmin, d)
                if point is not None:
                    dgoal = min(dgoal, float((st["ee_pos"] - goal_point(st, point)).norm()))
                held_any |= bool(st["cup_grasped"] > 0.5)
                if hit < 0 and bool(st["predicates"][args.goal - 1]):
                    hit = t + 1
                if args.trace:
                    c = float(clf.prob(model.encode(torch.as_tensor(px)[None]), args.goal))
                    print(f"  start {i} t={t + 1}: tcp {st['ee_pos'].numpy().round(3)} cup "
                          f"{st['cup_pos'].numpy().round(3)} C_{args.goal}={c:.3f}")
            if args.trace:  # the frame the planner ended on (what the classifier scored)
                import imageio.v3 as iio

                frame = np.asarray(px).repeat(4, 0).repeat(4, 1)
                iio.imwrite(f"outputs/bench/latent_probe_goal{args.goal}_start{i}.png", frame)
            runs.append({"reached_step": hit, "closest_tcp_cup_m": round(dmin, 3),
                         "closest_goal_m": round(dgoal, 3) if point else None,
                         "cup_held": held_any})
        out["mpc"] = {"goal": args.goal, "setting": args.setting, "starts": args.starts,
                      "reached": sum(r["reached_step"] > 0 for r in runs),
                      "median_closest_tcp_cup_m": float(np.median(
                          [r["closest_tcp_cup_m"] for r in runs])),
                      "median_closest_goal_m": float(np.median(
                          [r["closest_goal_m"] for r in runs])) if point else None,
                      "cup_held": sum(r["cup_held"] for r in runs), "runs": runs}
        print(f"MPC towards stage {args.goal} from '{args.setting}' ({args.starts} starts, "
              f"{args.steps} steps): reached {out['mpc']['reached']}, median closest "
              f"tcp-cup {out['mpc']['median_closest_tcp_cup_m']:.3f} m, cup held in "
              f"{out['mpc']['cup_held']}; median closest to the goal point "
              f"{out['mpc']['median_closest_goal_m']}", flush=True)
    if "steer" not in args.skip:
        # Can the model be steered at all? Plan on the densest reward the latent can give,
        # -|probe(z) - target| with the tcp probe, towards a point 5.5 cm above the cup's
        # bottom (reach's stage-1 pose) or above the button; the random planner is the floor.
        tcp_probe = fit_probe(enc(train.get(keys.PIXELS)),
                              train.get((keys.STATE, "ee_pos")).float())
        planner = build_planner(cfg, wm)
        steer = {}
        for who in ("latent_cem", "random"):
            runs = []
            for i in range(args.starts):
                px, st = env.reset(seed=TUNING_SEED + i)
                target = goal_point(st, args.steer_to)
                planner.reset()

                def reward(latents: torch.Tensor, target=target) -> torch.Tensor:
                    return -(tcp_probe(latents) - target).norm(dim=-1)

                dists = []
                for _ in range(args.steps):
                    if who == "random":
                        a = torch.rand(4) * 2 - 1
                    else:
                        with torch.no_grad():
                            z = model.encode(torch.as_tensor(px)[None])
                            a = torch.as_tensor(planner.plan(z, reward)).reshape(-1)
                    px, st = env.step(a.clamp(-1, 1))
                    dists.append(float((st["ee_pos"] - target).norm()))
                runs.append({"closest_m": round(min(dists), 3), "final_m": round(dists[-1], 3)})
            steer[who] = {"median_closest_m": float(np.median([r["closest_m"] for r in runs])),
                          "median_final_m": float(np.median([r["final_m"] for r in runs])),
                          "within_3cm": sum(r["closest_m"] <= 0.03 for r in runs),
                          "within_5cm": sum(r["closest_m"] <= 0.05 for r in runs),
                          "runs": runs}
            print(f"steer ({who}, {args.starts} starts, {args.steps} steps) to the "
                  f"{args.steer_to} target: median closest "
                  f"{steer[who]['median_closest_m']:.3f} m, final "
                  f"{steer[who]['median_final_m']:.3f} m, within 3 / 5 cm "
                  f"{steer[who]['within_3cm']} / {steer[who]['within_5cm']}", flush=True)
        out["steer"] = {"to": args.steer_to, **steer}
    out["wall_s"] = round(time.monotonic() - t0, 1)
    dest = Path("outputs/bench/latent_probe.json")
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(out, indent=2))
    print(f"wrote {dest} ({out['wall_s']} s). Rerun: PYTHONPATH=. .venv/bin/python "
          f"benchmarks/bench_latent_probe.py [--goal G --setting S] [-- overrides]")


if __name__ == "__main__":
    main()
