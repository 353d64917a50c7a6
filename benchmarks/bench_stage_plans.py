"""Which plan the world model and the privileged C_goal prefer: the scripted carry into the
slot, or letting the cup go now (rung 2's stage 2 of coffee, docs/diagnose.md).

Rung 2 started with the cup in the gripper (``diagnose.start=cup_in_gripper``) opens the
fingers short of the slot. Either the planner's objective itself ranks an early release
above the carry (the world model's imagined rollouts, or C_2 on them, are wrong), or the
objective ranks the carry higher and the CEM does not find it (the search). This bench
tells the two apart, on rung 2's cached world model and its privileged classifiers
(:func:`avid_rl.diagnostics.ladder.privileged_inputs` / ``privileged_classifiers``, the
same overrides as the rung-2 row):

* for each start (the eval env's ``--start`` setting on seeds ``--first-seed`` + i), the
  scripted robot plan from its ``lift`` waypoint on (carry over the slot, down, release) is
  played in the simulator; its actions are the ``scripted`` plan, and ``carry`` is the same
  actions with the fingers kept shut, ``release`` opens the fingers and holds still,
  ``hold`` keeps them shut and holds still;
* at every step t of the scripted carry, from the real frame's latent, each plan's next L
  actions (L = horizon x action repeat; the scripted one continued from t, padded with
  "open, still") get the planner's score: sum over the L imagined latents of log C_goal
  (``planner.reward_on=last``: the last one only; ``planner.reward_exp``: of C), and the
  CEM's own plan from that latent (a fresh search, the rung's planner settings) gets the
  same score;
* each plan is also played in the simulator from the start: C_goal on the real frames
  against C_goal on the imagined ones, and whether the stage's predicate holds at the end;
* the rung's own closed-loop policy (the CEM on C_goal) is played from each start: the
  step where its fingers first open, C_goal there, and whether the stage holds.

It prints the tables and writes ``--out`` (json) and a PNG beside it: the scores along the
carry (median over starts), and for the first start the real and imagined frames of the
scripted plan and the release and the real frames of the closed loop, C_goal under each.
Everything here reads the simulator: a diagnostic only.

Usage (the rung-2 row's overrides after ``--``; about 3 min on a cached model):

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_stage_plans.py \\
        [--starts 10] [--first-seed 30000] [--goal 2] -- task=coffee threads=2 [overrides]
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

PLANS = ("scripted", "carry", "release", "hold")
OPEN_STILL = (0.0, 0.0, 0.0, -1.0)
SHUT_STILL = (0.0, 0.0, 0.0, 1.0)
MAX_STEPS = 40  # of the scripted carry from the lift to the release


def scripted_carry(env, seed: int, goal_label: str = "out of slot") -> tuple[np.ndarray, int]:
    """Actions ``[T, 4]`` of the scripted robot plan from its lift to ``goal_label`` (the
    release done), played from ``env.reset(seed)``, and the step its fingers first open."""
    from avid_rl.sim.scripted import ScriptedController

    env.reset(seed=seed)
    composer = env.base.composer_env
    ctrl = ScriptedController("coffee", "robot", rng=seed, noise=0.1)
    ctrl.reset(composer)
    ctrl.start_at("lift")
    actions = []
    for _ in range(MAX_STEPS):
        if ctrl.waypoint == goal_label:
            break
        a = ctrl.act()
        env.step(torch.as_tensor(a))
        actions.append(a)
    actions = np.asarray(actions, dtype=np.float32)
    opened = np.flatnonzero(actions[:, 3] < 0)
    return actions, int(opened[0]) if len(opened) else len(actions)


def play(env, seed: int, actions: np.ndarray) -> tuple[list[torch.Tensor], list[bool]]:
    """Real frames (the start's and one per action) and the goal predicate after each."""
    pixels, state = env.reset(seed=seed)
    frames, holds = [torch.as_tensor(pixels)], []
    for a in actions:
        pixels, state = env.step(torch.as_tensor(a))
        frames.append(torch.as_tensor(pixels))
        holds.append(state)
    return frames, holds


def padded(actions: np.ndarray, t: int, length: int, fill=OPEN_STILL) -> torch.Tensor:
    """``actions[t : t + length]``, padded with ``fill`` past the plan's end."""
    out = np.tile(np.asarray(fill, dtype=np.float32), (length, 1))
    part = actions[t:t + length]
    out[:len(part)] = part
    return torch.as_tensor(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="outputs/bench/stage_plans.json")
    parser.add_argument("--starts", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=30000)
    parser.add_argument("--start", default="cup_in_gripper",
                        help="the eval env's setting each start begins in")
    parser.add_argument("--goal", type=int, default=2, help="the stage whose C_goal scores")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    args = parser.parse_args()
    if args.starts < 1:
        parser.error("--starts must be >= 1")
    print("command:", " ".join([".venv/bin/python", *sys.argv]), flush=True)

    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir
    from avid_rl.diagnostics import ladder
    from avid_rl.learning.evaluate import LatentStagePolicy
    from avid_rl.learning.stagewise import log_prob_reward
    from avid_rl.runs.components import build_planner
    from avid_rl.threads import configure_threads

    preset = [] if any(o.startswith("preset=") for o in args.overrides) else ["preset=quick"]
    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=[*preset, *args.overrides])
    if cfg.task.name != "coffee":
        parser.error(f"the scripted carry is coffee's; got task={cfg.task.name}")
    configure_threads(cfg.get("threads"))
    t0 = time.monotonic()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _, wm, model, train, _ = ladder.privileged_inputs(cfg, out.parent / "unused")
    clf = ladder.privileged_classifiers(cfg, train, model.encode, wm)
    planner = build_planner(cfg, wm)
    cem = planner.planner
    length = int(cem.horizon) * int(cem.action_repeat)
    last_only = cem.reward_on == "last"
    alpha = float(cfg.algorithm.alpha)
    goal = int(args.goal)
    log_c = log_prob_reward(clf, goal)

    def reward(latents: torch.Tensor) -> torch.Tensor:  # the planner's per-step score
        return log_c(latents).exp() if getattr(cem, "reward_exp", False) else log_c(latents)
    env = ladder._eval_env(cfg, args.start)
    print(f"loaded in {time.monotonic() - t0:.0f} s; scoring {length} imagined steps "
          f"({'the last' if last_only else 'all'}), C_{goal}, α = {alpha}", flush=True)

    @torch.no_grad()
    def encode(frames: list[torch.Tensor]) -> torch.Tensor:
        return model.encode(torch.stack(frames))

    @torch.no_grad()
    def imagine(z0: torch.Tensor, actions: torch.Tensor, member: int = 0) -> torch.Tensor:
        """Imagined latents ``[L, D]`` of ``actions [L, A]`` from ``z0 [D]`` (under the
        ensemble's head ``member``; 0: the model's own)."""
        z, out_ = z0.reshape(1, -1), []
        for a in actions:
            z = wm.transition(z, a.reshape(1, -1), member)
            out_.append(z[0])
        return torch.stack(out_)

    members = int(getattr(wm, "num_members", 1))

    @torch.no_grad()
    def spread(z0: torch.Tensor, actions: torch.Tensor) -> float | None:
        """The ensemble's disagreement about a plan: the std of its score over the model's
        mean-dynamics heads (what ``planner.ensemble_pessimism`` charges); None without."""
        if members < 2:
            return None
        scores = [reward(imagine(z0, actions, k)) for k in range(members)]
        return float(torch.stack([r[-1] if last_only else r.sum() for r in scores]).std())

    @torch.no_grad()
    def log_std(z0: torch.Tensor, actions: torch.Tensor) -> float:
        """The model's doubt about a plan: the sum over its imagined steps of the mean log
        std of p(s_{t+1} | s_t, a_t) (what ``planner.uncertainty_cost`` charges)."""
        z = imagine(z0, actions)
        before = torch.cat([z0.reshape(1, -1), z[:-1]])
        return float(wm.dynamics(before, actions)[1].log().mean(-1).sum())

    @torch.no_grad()
    def score(z0: torch.Tensor, actions: torch.Tensor) -> float:
        r = reward(imagine(z0, actions))
        return float(r[-1] if last_only else r.sum())

    @torch.no_grad()
    def cem_plan(z0: torch.Tensor) -> torch.Tensor:
        """The rung's CEM from ``z0`` (a fresh search): its plan, one action per model step."""
        cem.reset()
        cem.reward_fn = log_c
        plan = cem.plan(z0.reshape(1, -1))[0]
        return plan.repeat_interleave(int(cem.action_repeat), 0)

    def prob(z: torch.Tensor) -> np.ndarray:
        with torch.no_grad():
            return clf.prob(z, goal).reshape(-1).numpy()

    starts, along, strip = [], [], None
    for i in range(args.starts):
        seed = args.first_seed + i
        scripted, opens_at = scripted_carry(env, seed)
        plans = {"scripted": scripted,
                 "carry": np.concatenate([scripted[:, :3], np.ones_like(scripted[:, 3:])], 1),
                 "release": np.tile(np.asarray(OPEN_STILL, np.float32), (len(scripted), 1)),
                 "hold": np.tile(np.asarray(SHUT_STILL, np.float32), (len(scripted), 1))}
        row = {"seed": seed, "scripted_steps": len(scripted), "scripted_opens_at": opens_at}
        played = {}
        for name, actions in plans.items():
            frames, states = play(env, seed, actions)
            z = encode(frames)
            real = prob(z)
            imagined_z = imagine(z[0], torch.as_tensor(actions))
            imagined = prob(imagined_z)
            played[name] = (frames, z, real, imagined, imagined_z)
            final = bool(torch.as_tensor(states[-1]["predicates"]).reshape(-1)[goal - 1])
            row[name] = {"holds_at_end": final, "real_max": float(real[1:].max()),
                         "real_first_pass": int(np.argmax(real[1:] > alpha)) + 1
                         if (real[1:] > alpha).any() else None,
                         "imagined_end": float(imagined[-1]),
                         "imagined_max": float(imagined.max()),
                         "score_from_start": score(z[0], padded(actions, 0, length))}
        # along the scripted carry: each plan's score from the real latent at step t
        frames, z, real, _, _ = played["scripted"]
        steps = []
        for t in range(len(scripted)):
            cem_actions = cem_plan(z[t])[:length]
            ahead = padded(scripted, t, length)
            # the CEM's plan played in the simulator from the same state (the carry's first
            # t actions replayed), against what the model imagines of it
            cem_frames, cem_states = play(env, seed, np.concatenate(
                [scripted[:t], cem_actions.numpy()]))
            cem_real = prob(encode(cem_frames[t + 1:]))
            cem_holds = np.array([bool(torch.as_tensor(st["predicates"]).reshape(-1)[goal - 1])
                                  for st in cem_states[t:]])
            steps.append({
                "t": t, "real": float(real[t]),
                "scripted": score(z[t], ahead),
                "carry": score(z[t], padded(plans["carry"], t, length, SHUT_STILL)),
                "release": score(z[t], padded(plans["release"], 0, length)),
                "hold": score(z[t], padded(plans["hold"], 0, length)),
                "cem": score(z[t], cem_actions),
                "cem_opens": bool((cem_actions[:, 3] < 0).any()),
                "cem_imagined_mean": float(prob(imagine(z[t], cem_actions)).mean()),
                "cem_real_mean": float(cem_real.mean()), "cem_real_max": float(cem_real.max()),
                # C_goal > α on the CEM's real frames: where the stage holds, and where not
                "cem_true_passes": int(((cem_real > alpha) & cem_holds).sum()),
                "cem_false_passes": int(((cem_real > alpha) & ~cem_holds).sum()),
                "scripted_imagined_mean": float(prob(imagine(z[t], ahead)).mean()),
                "cem_log_std": log_std(z[t], cem_actions),
                "scripted_log_std": log_std(z[t], ahead),
                "cem_spread": spread(z[t], cem_actions),
                "scripted_spread": spread(z[t], ahead),
                "scripted_real_mean": float(real[t + 1:t + 1 + length].mean())})
        along.append(steps)
        row["release_beats_scripted"] = sum(s["release"] > s["scripted"] for s in steps)
        row["cem_beats_scripted"] = sum(s["cem"] > s["scripted"] for s in steps)
        # the rung's closed-loop policy from the same start
        policy = LatentStagePolicy(model, clf, planner, env.action_dim)
        policy.reseed(seed)
        policy.reset()
        pixels, state = env.reset(seed=seed)
        closed = {"opened_at": None, "prob_at_open": None, "first_pass": None}
        closed_frames, closed_probs = [], []
        for t in range(MAX_STEPS):
            p = policy.prob(torch.as_tensor(pixels), state, goal)
            closed_frames.append(torch.as_tensor(pixels))
            closed_probs.append(p)
            if p > alpha and closed["first_pass"] is None:
                closed["first_pass"] = t
                break  # the evaluation's segment stops here
            a = policy.act(torch.as_tensor(pixels), state, goal)
            if a[3] < 0 and closed["opened_at"] is None:
                closed["opened_at"], closed["prob_at_open"] = t, float(p)
            pixels, state = env.step(a)
        closed["holds"] = bool(torch.as_tensor(state["predicates"]).reshape(-1)[goal - 1])
        closed["unrecoverable"] = bool(state["unrecoverable"])
        row["closed_loop"] = closed
        starts.append(row)
        print(f"start {seed}: scripted {len(scripted)} steps (opens at {opens_at}), "
              f"holds {row['scripted']['holds_at_end']}; release beats it at "
              f"{row['release_beats_scripted']} / {len(steps)} steps, the CEM at "
              f"{row['cem_beats_scripted']}; closed loop opens at {closed['opened_at']}, "
              f"passes α at {closed['first_pass']}, holds {closed['holds']}", flush=True)
        if strip is None:
            strip = {name: played[name] for name in ("scripted", "release")}
            strip["closed loop"] = (closed_frames, None, np.asarray(closed_probs), None, None)

    n = len(starts)
    print(f"\n{n} starts ({args.start}, seeds {args.first_seed}+), C_{goal}, α = {alpha}:")
    print("| plan | the stage holds at the end (real) | real C max, median | passes α (real) "
          "| imagined C at the end, median | imagined C max, median | score from the start, "
          "median |")
    print("|---|---|---|---|---|---|---|")
    for name in PLANS:
        rows = [s[name] for s in starts]
        med = {k: float(np.median([r[k] for r in rows]))
               for k in ("real_max", "imagined_end", "imagined_max", "score_from_start")}
        print(f"| {name} | {sum(r['holds_at_end'] for r in rows)} / {n} | {med['real_max']:.3f} "
              f"| {sum(r['real_first_pass'] is not None for r in rows)} / {n} | "
              f"{med['imagined_end']:.3f} | {med['imagined_max']:.3f} | "
              f"{med['score_from_start']:.1f} |")
    total = sum(len(a) for a in along)
    best = {name: 0 for name in ("scripted", "carry", "release", "hold", "cem")}
    for steps in along:
        for s in steps:
            best[max(best, key=lambda k: s[k])] += 1
    print(f"\nalong the scripted carry ({total} steps over {n} starts), the plan the "
          "objective scores highest: " + ", ".join(f"{k} {v}" for k, v in best.items()))
    print(f"the CEM's own plan opens the fingers within its horizon at "
          f"{sum(s['cem_opens'] for a in along for s in a)} of {total} steps")
    flat = [s for a in along for s in a]
    print(f"mean C_{goal} over the next {length} steps, imagined / real (played from the same "
          f"state), median over the steps: the CEM's plan "
          f"{np.median([s['cem_imagined_mean'] for s in flat]):.3f} / "
          f"{np.median([s['cem_real_mean'] for s in flat]):.3f}; the scripted continuation "
          f"{np.median([s['scripted_imagined_mean'] for s in flat]):.3f} / "
          f"{np.median([s['scripted_real_mean'] for s in flat]):.3f}")
    print(f"the model's doubt (sum of the mean log std of its dynamics over the {length} "
          f"steps), median: the CEM's plan {np.median([s['cem_log_std'] for s in flat]):.2f}, "
          f"the scripted continuation {np.median([s['scripted_log_std'] for s in flat]):.2f}; "
          f"the CEM's is the larger at "
          f"{sum(s['cem_log_std'] > s['scripted_log_std'] for s in flat)} of {total} steps")
    if members > 1:
        print(f"the ensemble's disagreement (std of the score over its {members} heads), "
              f"median: the CEM's plan {np.median([s['cem_spread'] for s in flat]):.2f}, the "
              f"scripted continuation {np.median([s['scripted_spread'] for s in flat]):.2f}; "
              f"the CEM's is the larger at "
              f"{sum(s['cem_spread'] > s['scripted_spread'] for s in flat)} of {total} steps")
    with_pass = [s for s in flat if s["cem_true_passes"] + s["cem_false_passes"]]
    print(f"the CEM's plan played from the carry's states: C_{goal} > α on some frame from "
          f"{len(with_pass)} of {total} states, with the stage holding on one of them from "
          f"{sum(s['cem_true_passes'] > 0 for s in with_pass)}; passes with the stage "
          f"holding / not: {sum(s['cem_true_passes'] for s in flat)} / "
          f"{sum(s['cem_false_passes'] for s in flat)} frames")
    closed = [s["closed_loop"] for s in starts]
    opened = sum(c["opened_at"] is not None for c in closed)
    passed = sum(c["first_pass"] is not None for c in closed)
    print(f"closed loop: fingers opened before α in {opened} / {n}, passed α in {passed}, "
          f"the stage "
          f"holds in {sum(c['holds'] for c in closed)}, knocked over in "
          f"{sum(c['unrecoverable'] for c in closed)}")

    png = out.with_suffix(".png")
    write_figure(png, along, strip, goal, length, alpha, wm,
                 "C" if getattr(cem, "reward_exp", False) else "log C")
    out.write_text(json.dumps({"overrides": args.overrides, "start": args.start, "goal": goal,
                               "alpha": alpha, "length": length, "reward_on_last": last_only,
                               "starts": starts, "along": along}, indent=2))
    print(f"wrote {out} and {png} ({time.monotonic() - t0:.0f} s). Rerun: MUJOCO_GL=egl "
          f"PYTHONPATH=. .venv/bin/python benchmarks/bench_stage_plans.py --starts {n} "
          f"--first-seed {args.first_seed} -- {' '.join(args.overrides)}")


def write_figure(path: Path, along: list[list[dict]], strip: dict, goal: int, length: int,
                 alpha: float, world_model, scored: str = "log C") -> None:
    """Scores along the carry (median over starts, by step), and the first start's real and
    imagined frames of the scripted plan and the release, with C_goal under each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ("scripted", "carry", "release", "hold", "cem")
    T = max(len(a) for a in along)
    n_show = 12
    every = max(1, -(-len(strip["scripted"][0]) // n_show))  # the whole carry in 12 frames
    fig = plt.figure(figsize=(13.2, 10.5))
    grid = fig.add_gridspec(6, n_show, height_ratios=[2.4, 1, 1, 1, 1, 1])
    ax = fig.add_subplot(grid[0, :])
    for name in names:
        med = [np.median([a[t][name] for a in along if t < len(a)]) for t in range(T)]
        ax.plot(range(T), med, marker="o", ms=3, label=name)
    ax.set_xlabel("step of the scripted carry")
    ax.set_ylabel(f"sum of {scored}_{goal}, {length} imagined steps")
    ax.set_title("the planner's score of each plan from the real latent along the scripted "
                 "carry (median over starts)")
    ax.legend(ncol=5, fontsize=8)
    rows = [("scripted", False), ("scripted", True), ("release", False), ("release", True),
            ("closed loop", False)]
    with torch.no_grad():
        for r, (name, imagined) in enumerate(rows, start=1):
            frames, z, real, imag, imag_z = strip[name]
            for c in range(n_show):
                t = c * every
                if t >= len(frames):
                    break
                axc = fig.add_subplot(grid[r, c])
                if imagined:  # step 0: the start's own latent, decoded
                    latent = z[0] if t == 0 else imag_z[t - 1]
                    img = world_model.decode_pixels(latent.reshape(1, -1))[0].numpy()
                    p = real[0] if t == 0 else imag[t - 1]
                else:
                    img, p = frames[t].numpy(), real[t]
                axc.imshow(img)
                axc.set_xticks([])
                axc.set_yticks([])
                axc.set_xlabel(f"t={t}: {p:.2f}", fontsize=7,
                               color="green" if p > alpha else "black")
                if c == 0:
                    axc.set_ylabel(f"{name}\n{'imagined' if imagined else 'real'}", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    main()
