"""Do AVID's classifiers, before any feedback, fire where a stage is done on the robot?

AVID's C_i learns from the translated instruction images (positives) and the random
robot frames (negatives). The scripted robot demos are in neither, and they do each
stage on the robot, so they are a clean test: C_i should pass alpha at a stage's onset
(the first frame its predicate holds) and stay below alpha well before it. For each
stage this prints, from the main job's cached phases for the overrides (trained if
missing):

- C_i on its own instruction images (median, share above alpha): a classifier that
  cannot pass alpha there never makes Algorithm 1 ask;
- over the scripted robot demos: the share whose highest C_i over the onset and the 3
  frames after (3 + ``instructions.delay``) passes alpha ("hit"), and the share whose
  C_i passes alpha 4 or more frames *before* the onset ("early": a false stop on the way);
- on the random robot frames (the negatives' own pool): recall and false-positive rate
  at alpha against the simulator's predicates.

It also draws C_i along the demos, aligned at each stage's onset (median and the
10-90 % band), and, at the goal itself, compares the demo frames up to 8 steps before the
onset with those up to 8 after, both within 2 cm of the tcp at the onset (so the fingers,
not the arm's position, differ): C_i's median on each, and how well a linear read-out of
the latent tells them apart (leave-one-demo-out logistic regression, balanced accuracy),
and the planner's reward there (``log_prob``, median before / after): a reward that is
higher before the onset than after it makes the planner hold the open fingers beside a
handle rather than close them. From those open-fingered frames it also imagines, with the
world model and the planner's horizon, holding still while the fingers close against
holding still while they open (the planner's score of each) and counts how often a fresh
CEM plan closes them first. The predicates and the tcp are the simulator's: a
diagnostic, never AVID's reward.

Rerun (figures in docs/diagnose.md):

    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_classifiers.py -- translator=oracle
    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_classifiers.py -- \
        translator=oracle classifier.train.hold_positives=3
    # after Algorithm 1: the run's checkpoint, with the overrides the run was made with
    MUJOCO_GL=egl PYTHONPATH=. .venv/bin/python benchmarks/bench_classifiers.py \
        --run outputs/runs/<task>/<preset>/<name>/seed0 -- <the run's overrides>
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from pathlib import Path

import torch

import avid_rl  # noqa: F401  (torch before dm_control)

BEFORE, AFTER = 12, 8  # steps drawn around each onset
EARLY = 4  # "early" = above alpha at least this many steps before the onset
AT_GOAL_STEPS, AT_GOAL_RADIUS = 8, 0.02  # frames around the onset at the onset's tcp


def demo_onsets(labels: torch.Tensor, episodes: torch.Tensor
                ) -> Iterator[tuple[torch.Tensor, int]]:
    """Per episode with an onset: its frame indices and the onset's step within them."""
    for ep in torch.unique(episodes).tolist():
        idx = torch.nonzero(episodes == ep).flatten()
        on = torch.nonzero(labels[idx]).flatten()
        if len(on):
            yield idx, int(on[0])


def at_goal_frames(labels: torch.Tensor, episodes: torch.Tensor, tcp: torch.Tensor
                   ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Per demo with an onset: indices of the frames up to ``AT_GOAL_STEPS`` before it and
    from it on, each within ``AT_GOAL_RADIUS`` m of the tcp at the onset."""
    before, after = [], []
    for idx, t in demo_onsets(labels, episodes):
        near = (tcp[idx] - tcp[idx[t]]).norm(dim=-1) < AT_GOAL_RADIUS
        b = [i for i in range(max(0, t - AT_GOAL_STEPS), t) if near[i]]
        a = [i for i in range(t, min(len(idx), t + AT_GOAL_STEPS)) if near[i]]
        if b and a:
            before.append(idx[b])
            after.append(idx[a])
    return before, after


def _logistic(x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """L2-regularised logistic regression (weights, bias) by L-BFGS."""
    w = torch.zeros(x.shape[1], requires_grad=True)
    c = torch.zeros(1, requires_grad=True)
    opt = torch.optim.LBFGS([w, c], max_iter=100)

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(
            x @ w + c, y) + 1e-2 * w.pow(2).sum()
        loss.backward()
        return loss

    with torch.enable_grad():
        opt.step(closure)
    return w.detach(), c.detach()


def separability(latents: torch.Tensor, before: list[torch.Tensor],
                 after: list[torch.Tensor]) -> float:
    """Leave-one-demo-out balanced accuracy of a logistic read-out of ``latents``: before
    (0) vs after (1) the onset."""
    x = torch.cat([latents[torch.cat(before)], latents[torch.cat(after)]])
    x = (x - x.mean(0)) / (x.std(0) + 1e-6)
    y = torch.cat([torch.zeros(sum(map(len, before))), torch.ones(sum(map(len, after)))])
    demo = torch.cat([torch.full((len(i),), k) for part in (before, after)
                      for k, i in enumerate(part)])
    hit: dict[int, list[bool]] = {0: [], 1: []}
    for k in range(len(before)):
        train, test = demo != k, demo == k
        w, c = _logistic(x[train], y[train])
        pred = (x[test] @ w + c > 0).float()
        for cls in (0, 1):
            m = y[test] == cls
            hit[cls] += (pred[m] == cls).tolist()
    return 0.5 * (sum(hit[0]) / len(hit[0]) + sum(hit[1]) / len(hit[1]))


GRIP = 3  # the grip's index in the Sawyer's action (> 0 closes the fingers)


def goal_choice(world_model: torch.nn.Module, planner: object, reward_fn: object,
                starts: torch.Tensor, max_plans: int = 40) -> tuple[float, float]:
    """At open-fingered frames beside a stage's goal: the planner's score of holding still
    with the fingers closing minus holding still with them opening (median over
    ``starts``, imagined by the world model and summed like the planner sums), and the
    share of fresh CEM plans whose first grip action closes them."""
    H, A = planner.horizon, planner.action_dim
    hold = torch.zeros(2, H, A)
    hold[0, :, GRIP], hold[1, :, GRIP] = 1.0, -1.0
    z = starts.repeat_interleave(2, 0)
    seq = hold.repeat(len(starts), 1, 1)
    steps = []
    for t in range(H):
        z = world_model.transition(z, seq[:, t])
        steps.append(z)
    latents = torch.stack(steps, 1)  # [2N, H, D]
    reward = reward_fn(latents)
    score = reward[:, -1] if planner.reward_on == "last" else reward.sum(-1)
    gap = (score[0::2] - score[1::2]).median()
    planner.reward_fn = reward_fn
    closes = []
    for start in starts[:max_plans]:
        planner.reset()
        closes.append(bool(planner.plan(start[None])[0, 0, GRIP] > 0))
    return float(gap), sum(closes) / len(closes)


def onset_windows(scores: torch.Tensor, labels: torch.Tensor, episodes: torch.Tensor,
                  delay: int = 0) -> tuple[list[float], list[float], list[torch.Tensor]]:
    """Per episode with an onset: the highest score over onset..onset+3 (+ ``delay``, the
    steps ``instructions.delay`` moves the instruction frames past the onset), the highest
    score at least ``EARLY`` steps before it, and the scores from ``BEFORE`` steps before to
    ``AFTER`` after (NaN-padded)."""
    hits, early, curves = [], [], []
    for idx, t in demo_onsets(labels, episodes):
        s = scores[idx]
        hits.append(float(s[t:t + 4 + delay].max()))
        early.append(float(s[:t - EARLY + 1].max()) if t - EARLY + 1 > 0 else 0.0)
        curve = torch.full((BEFORE + AFTER + 1,), float("nan"))
        lo, hi = max(0, t - BEFORE), min(len(s), t + AFTER + 1)
        curve[lo - t + BEFORE:hi - t + BEFORE] = s[lo:hi]
        curves.append(curve)
    return hits, early, curves


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--png", default="outputs/bench/classifiers_on_demos.png")
    parser.add_argument("--run", default=None,
                        help="a main-job run folder: score the world model and classifiers "
                             "of its Algorithm 1 checkpoint (after the online loop) instead "
                             "of the cached phases' (before it)")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides (after --)")
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from hydra import compose, initialize_config_dir

    from avid_rl import config_dir, keys
    from avid_rl.diagnostics.ladder import stage_labels
    from avid_rl.learning.stagewise import log_prob_reward
    from avid_rl.runs.components import build_planner
    from avid_rl.runs.phases import encode, load_dataset, load_instructions, trained_components

    with initialize_config_dir(config_dir(), version_base="1.3"):
        preset = [] if any(o.startswith("preset=") for o in args.overrides) else ["preset=quick"]
        cfg = compose("config", overrides=[*preset, *args.overrides])
    summary, _, world_model, clf = trained_components(cfg)
    if args.run:
        from avid_rl.learning.stagewise import load_trained
        from avid_rl.runs.components import LatentModel, to_plain

        train = Path(args.run) / "train"  # load_trained names it when it has no checkpoint
        load_trained(train, LatentModel(world_model, to_plain(cfg.world_model.train), train),
                     clf)  # into world_model and clf in place
    alpha = float(cfg.algorithm.alpha)
    delays = cfg.instructions.delay  # one number, or one per stage 1..S
    planner = build_planner(cfg, world_model).planner
    instructions = load_instructions(summary["instructions"])
    demos = load_dataset(summary["data"], "robot_demos").frames.to_tensordict()
    robot = load_dataset(summary["data"], "robot_random").frames.to_tensordict()
    out: dict = {"overrides": args.overrides, "task": cfg.task.name, "alpha": alpha,
                 "stages": {}}
    with torch.no_grad():
        z_demo = encode(world_model, demos.get(keys.PIXELS))
        z_robot = encode(world_model, robot.get(keys.PIXELS))
        lab_demo, lab_robot = stage_labels(demos), stage_labels(robot)
        stages = [s for s in sorted(instructions) if s > 0]
        fig, axes = plt.subplots(1, len(stages), figsize=(4 * len(stages), 3.2), squeeze=False)
        print(f"{cfg.task.name}, alpha {alpha}, {' '.join(args.overrides) or 'quick defaults'}")
        print("| stage | C on its instruction images: median, > alpha | scripted demos: hit, "
              "early | random frames: recall, false-positive rate | at the goal's tcp: C "
              "before / after the onset, latent's balanced accuracy | there: the planner's reward "
              "log C before / after; close - open over the horizon; plans closing |")
        print("|---|---|---|---|---|---|")
        for ax, s in zip(axes[0], stages, strict=True):
            own = clf.prob(encode(world_model, instructions[s]), s)
            c_demo, c_robot = clf.prob(z_demo, s), clf.prob(z_robot, s)
            hits, early, curves = onset_windows(c_demo, lab_demo[:, s],
                                                demos.get(keys.EPISODE).flatten(),
                                                int(delays if isinstance(delays, int)
                                                    else delays[s - 1]))
            before, after = at_goal_frames(lab_demo[:, s], demos.get(keys.EPISODE).flatten(),
                                           demos.get((keys.STATE, "ee_pos")))
            pos = lab_robot[:, s]
            row = {
                "instruction_median": round(float(own.median()), 3),
                "instruction_above_alpha": round(float((own > alpha).float().mean()), 3),
                "demos": len(hits),
                "hit": round(sum(h > alpha for h in hits) / max(len(hits), 1), 3),
                "early": round(sum(e > alpha for e in early) / max(len(early), 1), 3),
                "random_recall": round(float((c_robot[pos] > alpha).float().mean()), 3)
                if pos.any() else None,
                "random_false_positive_rate": round(float((c_robot[~pos] > alpha).float()
                                                          .mean()), 4),
                "at_goal_demos": len(before),
            }
            if before:
                row["at_goal_C_before"] = round(float(c_demo[torch.cat(before)].median()), 3)
                row["at_goal_C_after"] = round(float(c_demo[torch.cat(after)].median()), 3)
                row["at_goal_latent_accuracy"] = round(separability(z_demo, before, after), 3)
                reward = clf.log_prob(z_demo, s)  # the planner's reward (its own heads)
                row["at_goal_reward_before"] = round(float(reward[torch.cat(before)].median()), 3)
                row["at_goal_reward_after"] = round(float(reward[torch.cat(after)].median()), 3)
                gap, closes = goal_choice(world_model, planner, log_prob_reward(clf, s),
                                          z_demo[torch.cat(before)])
                row["at_goal_close_minus_open"] = round(gap, 3)
                row["at_goal_plans_closing"] = round(closes, 3)
            out["stages"][s] = row
            recall = "-" if row["random_recall"] is None else f"{row['random_recall']:.2f}"
            print(f"| {s} | {row['instruction_median']:.2f}, {row['instruction_above_alpha']:.0%}"
                  f" | {row['hit']:.0%}, {row['early']:.0%} of {row['demos']} | {recall}, "
                  f"{row['random_false_positive_rate']:.3f} | " + (
                      f"{row['at_goal_C_before']:.2f} / {row['at_goal_C_after']:.2f}, "
                      f"{row['at_goal_latent_accuracy']:.2f} ({len(before)} demos) | "
                      f"{row['at_goal_reward_before']:.2f} / {row['at_goal_reward_after']:.2f}; "
                      f"{row['at_goal_close_minus_open']:+.2f}; "
                      f"{row['at_goal_plans_closing']:.0%} |"
                      if before else "- | - |"))
            if curves:
                c = torch.stack(curves)
                steps = torch.arange(-BEFORE, AFTER + 1)
                ax.fill_between(steps, c.nanquantile(0.1, 0), c.nanquantile(0.9, 0), alpha=0.3)
                ax.plot(steps, c.nanmedian(0).values, label="median over demos")
            ax.axhline(alpha, color="k", ls="--", lw=0.8, label="alpha")
            ax.axvline(0, color="r", lw=0.8, label="onset")
            ax.set(title=f"C_{s} along the scripted robot demos", xlabel="steps from onset",
                   ylim=(0, 1))
        axes[0][0].legend(loc="upper left", fontsize=7)
        fig.suptitle(" ".join(args.overrides) or "quick defaults", fontsize=8)
        fig.tight_layout()
        Path(args.png).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.png, dpi=110)
    print(f"picture: {args.png}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
