"""Evaluation as in the paper's §V: N trials on new seeds, no feedback, strict predicates.

One evaluator and one success rule serve every method (AVID, the diagnostic ladder's rungs
and the comparisons): :func:`run_policy_trial` drives any :class:`StagePolicy` and scores it
with :func:`advance_stage`, the in-order "highest stage reached" on the simulator's strict
predicates. Stage-aware policies run the forward/reset behaviour (MPC towards C_stage; while
C_stage ≤ α reset with C_{stage-1} and retry, up to ``max_tries`` (default K) times; then move
on, and a stage not reached by then ends the trial); the others act for ``max_steps``.
Success of stage i is cumulative ("up to and including stage i"). An unrecoverable state
also ends the trial (no manual interventions at evaluation time).

Outputs (in ``out_dir``): ``trials.csv`` (one row per trial, one layout for all methods),
``eval.json`` (rates, 95% Wilson intervals, counters), ``table.md`` (the paper's Table II
layout), ``feedback.png`` (the Fig. 5 analogue from the training query log) and a few
rollout videos, each with its per-step trace (``trial_XX_trace.csv``: goal, C_goal, stage
reached, predicates).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from tqdm.auto import tqdm

from avid_rl.data.collect import SHUT_CLOSURE
from avid_rl.files import CHECKPOINT, atomic_write, load_checkpoint, save_figure
from avid_rl.learning.oracles import read_query_log, write_query_csv
from avid_rl.learning.stagewise import (
    ATTEMPT_LOG,
    QUERY_LOG,
    AlgorithmConfig,
    Classifiers,
    Env,
    Model,
    Planner,
    Segment,
    classifier_prob,
    load_trained,
    mpc_segment,
    observed_latent,
    plan_action,
)
from avid_rl.planners.base import reseed_if_able

log = logging.getLogger("avid_rl")

Z95 = 1.959963984540054


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """95% Wilson score interval for a binomial proportion (good at 0/10 and 10/10 too)."""
    if trials <= 0:
        raise ValueError(f"trials must be > 0, got {trials}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must be in 0..{trials}, got {successes}")
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


TRIALS_FILE = "trials.csv"  # one row per trial, written by every evaluation

PROTOCOL_VERSION = 3
"""The evaluation protocol's version, written into every ``results.json``. Bump it when the
success rule or the trial layout changes: ``launch/aggregate.py`` refuses to pool runs
written under another version. (1: two evaluators with different rules; 2: one rule;
3: a stop rule's stop ends the stage whatever its frame reads, where 2 reset and retried
after a ``peak`` stop on a frame at or below α; ``trials.csv`` says how each stage ended.)"""


def advance_stage(reached: int, state: dict[str, Any]) -> int:
    """The one success rule: the highest stage reached *in order* so far.

    Stage ``i`` is reached once its strict predicate holds after stage ``i-1`` was reached
    (``state["predicates"]``, bool ``[S]``, entry ``i-1`` for stage ``i``). An env that keeps
    the same in-order counter itself (``AvidEnv``'s ``stage`` key) may report it as
    ``state["stage"]`` instead. The counter never goes back.
    """
    predicates = state.get("predicates")
    if predicates is not None:
        p = np.asarray(torch.as_tensor(predicates).cpu().numpy(), dtype=bool).reshape(-1)
        while reached < p.size and p[reached]:
            reached += 1
    if state.get("stage") is not None:
        reached = max(reached, int(torch.as_tensor(state["stage"]).reshape(-1)[0]))
    return reached


def holds_now(state: dict[str, Any], stage: int) -> bool:
    """Stage ``stage``'s strict predicate holds on this frame (True where the env reports
    only its in-order counter; stage 0 always holds)."""
    predicates = state.get("predicates")
    if stage <= 0 or predicates is None:
        return True
    return bool(torch.as_tensor(predicates).reshape(-1)[stage - 1])


@dataclass
class TrialResult:
    """One evaluation trial: stages 1..``stages_passed`` succeeded, in order."""

    trial: int
    seed: int
    stages_passed: int  # cumulative: stages 1..stages_passed all succeeded
    stage_ok: list[bool]
    tries: list[int]  # forward tries used per stage attempted (stage-aware methods)
    steps: int
    unrecoverable: bool
    wall_s: float
    first_step: list[int] = field(default_factory=list)  # step stage i was reached, -1 never
    # per stage attempted (stage-aware methods), how the policy left it: "stop" (its stop
    # rule said done), "tries" (out of forward tries) or "unrecoverable"
    ends: list[str] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list, repr=False)
    # recorded trials: per step, the goal, C_goal on the frame it made (where the stop
    # test read it, else NaN), the stage reached and the predicates (beside the video)
    trace: list[dict[str, Any]] = field(default_factory=list, repr=False)


def reached_counts(trials: list[TrialResult], num_stages: int) -> list[int]:
    """Per stage, the trials that reached it (in order) at some step, whether or not it
    held when the policy left the stage: ``reached - successes`` counts a policy that gets
    there but does not stop there."""
    return [sum(bool(t.first_step) and t.first_step[i] >= 0 for t in trials)
            for i in range(num_stages)]


STAGE_END_ROWS = ("stopped, held", "stopped, reached but lost", "stopped, never reached",
                  "out of tries, held", "out of tries, reached but lost",
                  "out of tries, never reached", "unrecoverable")
"""How a trial left a stage: by its stop rule (C_stage said done) or out of forward tries,
with the stage held on that frame, reached earlier and lost, or never reached at all (a
stop there is a false stop); or in an unrecoverable state."""


def stage_end_counts(trials: list[TrialResult], num_stages: int) -> list[dict[str, int]]:
    """Per stage, the trials that entered it counted by :data:`STAGE_END_ROWS` (stage-aware
    policies only: a trial without ``ends`` is not counted). This is what splits a stage's
    failures into the reward's (false stops, missed grasps) and the planner's (never
    reached)."""
    counts = [dict.fromkeys(STAGE_END_ROWS, 0) for _ in range(num_stages)]
    for t in trials:
        for i, end in enumerate(t.ends[:num_stages]):
            if end == "unrecoverable":
                row = end
            else:
                held = t.stages_passed > i
                reached = bool(t.first_step) and t.first_step[i] >= 0
                how = "held" if held else "reached but lost" if reached else "never reached"
                row = f"{'stopped' if end == 'stop' else 'out of tries'}, {how}"
            counts[i][row] += 1
    return counts


def format_stage_ends(result: EvalResult) -> str:
    """:func:`stage_end_counts` as a markdown table (a row per way out, a column per stage
    some trial entered); "" when no trial recorded how it left a stage."""
    counts = stage_end_counts(result.trials, result.num_stages)
    entered = [i for i, c in enumerate(counts) if sum(c.values())]
    if not entered:
        return ""
    lines = ["| how the stage was left | " + " | ".join(f"stage {i + 1}" for i in entered)
             + " |", "|---|" + "---|" * len(entered)]
    lines += [f"| {row} | " + " | ".join(str(counts[i][row]) for i in entered) + " |"
              for row in STAGE_END_ROWS]
    return "\n".join(lines) + "\n"


@dataclass
class EvalResult:
    """Per-stage cumulative success over the trials, with intervals and counters."""

    num_stages: int
    trials: list[TrialResult]
    successes: list[int]
    rates: list[float]
    intervals: list[tuple[float, float]]
    wall_s: float
    training: dict[str, Any] = field(default_factory=dict)
    files: dict[str, str] = field(default_factory=dict)
    # what the evaluation ran with that training may not have (the planner's settings),
    # so that a second evaluation's eval.json says how it was made
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def reached(self) -> list[int]:
        """:func:`reached_counts` of these trials (a diagnostic; success is
        :attr:`successes`)."""
        return reached_counts(self.trials, self.num_stages)

    def to_json(self) -> dict[str, Any]:
        return {"num_stages": self.num_stages, "n_trials": len(self.trials),
                "successes": self.successes, "rates": self.rates, "reached": self.reached,
                "intervals": [list(iv) for iv in self.intervals], "wall_s": self.wall_s,
                "stage_ends": stage_end_counts(self.trials, self.num_stages),
                "training": self.training, "settings": self.settings, "files": self.files,
                "trials": [{k: v for k, v in asdict(t).items() if k not in ("frames", "trace")}
                           for t in self.trials]}


@runtime_checkable
class StagePolicy(Protocol):
    """What the evaluation's stage machine needs: a success score and an action, per stage.

    AVID's is :class:`LatentStagePolicy` (encoder + classifiers + latent planner); the
    diagnostic ladder plugs in others (a planner in the true simulator scored by the
    predicates, privileged classifiers) so that every rung is scored by the same machine.
    A policy that samples also has ``reseed(seed)``, called at every trial start (see
    :func:`run_policy_trial`), so that a trial is a function of its seed alone.
    """

    def reset(self) -> None:
        """A new MPC segment starts (forget warm starts)."""

    def prob(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> float:
        """Success score of ``stage`` on the current frame, in [0, 1] (thresholded at α)."""

    def act(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> torch.Tensor:
        """The action float32 [A] in [-1, 1] to take now towards ``stage``."""


class LatentStagePolicy:
    """AVID's policy: encode the frame, score with C_stage, plan with ``log C_stage``."""

    def __init__(self, model: Model, classifiers: Classifiers, planner: Planner,
                 action_dim: int) -> None:
        self.model, self.classifiers, self.planner = model, classifiers, planner
        self.action_dim = int(action_dim)
        self._last: tuple[torch.Tensor, torch.Tensor] | None = None

    def _latent(self, pixels: torch.Tensor, state: dict[str, Any]) -> torch.Tensor:
        if self._last is None or self._last[0] is not pixels:  # one encoding per frame
            # the env's LatentEncode output when it has one (nothing retrains during
            # evaluation, so it is never stale), else encoded here
            self._last = (pixels, observed_latent(self.model, pixels, state))
        return self._last[1]

    def reset(self) -> None:
        self.planner.reset()

    def reseed(self, seed: int) -> None:
        reseed_if_able(self.planner, seed)

    def prob(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> float:
        return classifier_prob(self.classifiers, self._latent(pixels, state), stage)

    def act(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> torch.Tensor:
        observe = getattr(self.planner, "observe_fingers", None)
        if observe is not None and "grip" in state:  # the robot's own sensor, not the sim's
            observe(float(torch.as_tensor(state["grip"]).reshape(-1)[0]) > SHUT_CLOSURE)
        return plan_action(self.planner, self.classifiers, self._latent(pixels, state), stage,
                           self.action_dim)


def run_policy_trial(env: Env, policy: StagePolicy, cfg: AlgorithmConfig, seed: int,
                     trial: int = 0, record: bool = False, max_steps: int | None = None
                     ) -> TrialResult:
    """One feedback-free trial, scored on ground truth by the one success rule.

    The rule: stages count in order (:func:`advance_stage`), and the stage a policy is in
    when it leaves it must hold at that moment (:func:`holds_now`; a cup put on the cabinet
    that then topples is a failure, as in the paper).

    A stage-aware policy (the default; ``policy.stage_aware = False`` opts out) runs the
    paper's forward/reset behaviour: for each stage, MPC towards it for
    ``cfg.attempt_steps``; while its score says "not yet" (≤ α) reset towards the previous
    stage and retry, up to ``cfg.eval.max_tries`` (default K) forward tries; then it leaves
    the stage, which counts if it was reached and holds now; the first that does not ends
    the trial. A policy that does not know stages (BC, BCO, TCN, ...) acts for ``max_steps``
    steps and leaves its highest stage only at the end of the trial, so that stage must
    still hold then. An unrecoverable state (no manual interventions at evaluation) ends
    any trial.

    A trial is a function of its seed: the env resets on it, and torch's global generator
    and the policy's own (its ``reseed``, when it has one) restart from it. Without that a
    trial's planner draws would depend on how many plans the trials before it made, and two
    evaluations of one checkpoint that differ only in how they score (another predicate,
    fewer trials) would not roll out the same trials.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        reseed_if_able(policy, seed)
        return _policy_trial(env, policy, cfg, seed, trial, record, max_steps)


def _policy_trial(env: Env, policy: StagePolicy, cfg: AlgorithmConfig, seed: int, trial: int,
                  record: bool, max_steps: int | None) -> TrialResult:
    """:func:`run_policy_trial`'s body, once the trial's generators are seeded."""
    t0 = time.monotonic()
    S = int(env.num_stages)
    max_tries = cfg.eval.max_tries or cfg.K
    reset_steps = cfg.reset_steps if cfg.reset_steps is not None else cfg.attempt_steps
    stage_aware = bool(getattr(policy, "stage_aware", True))
    if not stage_aware and (max_steps is None or max_steps < 1):
        raise ValueError(f"a policy without stages needs max_steps >= 1, got {max_steps}")
    pixels, state = env.reset(seed=seed)
    current = [torch.as_tensor(pixels), state]
    frames = [np.asarray(current[0])] if record else []
    trace: list[dict[str, Any]] = []
    first = [-1] * S
    reached = advance_stage(0, state)
    first[:reached] = [0] * reached
    steps = 0
    unrecoverable = False

    def step(goal: int) -> bool:
        """One env step of the policy towards ``goal``; False when the trial must end."""
        nonlocal steps, reached, unrecoverable
        action = torch.as_tensor(policy.act(current[0], current[1], goal))
        pix, st = env.step(action.reshape(-1).to(torch.float32).clamp(-1.0, 1.0), goal=goal)
        current[0], current[1] = torch.as_tensor(pix), st
        steps += 1
        now = advance_stage(reached, st)
        for i in range(reached, now):
            first[i] = steps
        reached = now
        if record:
            frames.append(np.asarray(current[0]))
            predicates = st.get("predicates")
            trace.append({"step": steps, "goal": goal, "score": float("nan"),
                          "reached": reached,
                          "predicates": "" if predicates is None else "".join(
                              str(int(v)) for v in torch.as_tensor(predicates).reshape(-1))})
        unrecoverable = bool(torch.as_tensor(st.get("unrecoverable", False)).any())
        return not unrecoverable

    def scored(goal: int) -> float:
        """C_goal of the current frame; a recorded trial keeps it on the step that made
        the frame (the stop tests' readings, the one that stopped an attempt included)."""
        p = float(policy.prob(current[0], current[1], goal))
        if trace and trace[-1]["goal"] == goal and math.isnan(trace[-1]["score"]):
            trace[-1]["score"] = p
        return p

    def mpc(goal: int, n: int) -> Segment:
        policy.reset()
        return mpc_segment(n, lambda: scored(goal), lambda: step(goal), cfg.alpha,
                           cfg.stop_on_threshold, track_highest=False,
                           stop_at=cfg.stop_rule(goal))

    tries: list[int] = []
    ends: list[str] = []
    passed = 0
    if not stage_aware:
        policy.reset()
        for _ in range(int(max_steps or 0)):
            if reached >= S or not step(S):
                break
        passed = reached if not unrecoverable and holds_now(current[1], reached) \
            else max(0, reached - 1)
    else:
        for stage in range(1, S + 1):
            used, end = 0, "tries"
            for used in range(1, max_tries + 1):
                segment = mpc(stage, cfg.attempt_steps)
                if not segment.completed:
                    break
                if segment.stopped or scored(stage) > cfg.alpha:
                    end = "stop"
                    break
                if used == max_tries or not mpc(stage - 1, reset_steps).completed:
                    break
            tries.append(used)
            ends.append("unrecoverable" if unrecoverable else end)
            if unrecoverable or reached < stage or not holds_now(current[1], stage):
                break
            passed = stage
    return TrialResult(trial=trial, seed=seed, stages_passed=passed,
                       stage_ok=[i < passed for i in range(S)], tries=tries, steps=steps,
                       unrecoverable=unrecoverable, wall_s=time.monotonic() - t0,
                       first_step=first, ends=ends, frames=frames, trace=trace)


def run_trial(env: Env, model: Model, classifiers: Classifiers, planner: Planner,
              cfg: AlgorithmConfig, seed: int, trial: int = 0, record: bool = False
              ) -> TrialResult:
    """One feedback-free trial of AVID's latent policy (see :func:`run_policy_trial`)."""
    policy = LatentStagePolicy(model, classifiers, planner, int(env.action_dim))
    return run_policy_trial(env, policy, cfg, seed, trial=trial, record=record)


def evaluate(env: Env, model: Model, classifiers: Classifiers, planner: Planner,
             cfg: AlgorithmConfig, out_dir: str | os.PathLike,
             training: dict[str, Any] | None = None, run_dir: str | os.PathLike | None = None,
             image_scale: int = 4, task: str = "task",
             settings: dict[str, Any] | None = None) -> EvalResult:
    """Run ``cfg.eval.trials`` trials of AVID's latent policy; write the results.

    ``training`` is the trainer's :meth:`summary` (key presses, images, interventions);
    ``run_dir`` the training run folder, whose query log gives the Fig. 5 plot (and is
    copied as ``queries.csv``); ``task`` names the table's columns; ``settings`` (e.g. the
    planner's) are written to ``eval.json`` as they are.
    """
    policy = LatentStagePolicy(model, classifiers, planner, int(env.action_dim))
    return evaluate_policy(env, policy, cfg, out_dir, training=training, run_dir=run_dir,
                           image_scale=image_scale, task=task, desc="AVID evaluation",
                           settings=settings)


def evaluate_policy(env: Env, policy: StagePolicy, cfg: AlgorithmConfig,
                    out_dir: str | os.PathLike, training: dict[str, Any] | None = None,
                    run_dir: str | os.PathLike | None = None, image_scale: int = 4,
                    task: str = "task", desc: str = "evaluation",
                    max_steps: int | None = None,
                    settings: dict[str, Any] | None = None) -> EvalResult:
    """Run ``cfg.eval.trials`` trials of any :class:`StagePolicy` on seeds
    ``cfg.eval.seed + i`` under the one protocol; write trials.csv, table.md, eval.json,
    videos (and the feedback plot when ``run_dir`` has a query log)."""
    ev = cfg.eval
    if ev.trials < 1:
        raise ValueError(f"eval.trials must be >= 1, got {ev.trials}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    S = int(env.num_stages)
    trials = []
    for i in tqdm(range(ev.trials), desc=desc, disable=not cfg.progress, leave=False):
        trials.append(run_policy_trial(env, policy, cfg, seed=ev.seed + i, trial=i,
                                       record=i < ev.videos, max_steps=max_steps))
        t = trials[-1]  # a killed evaluation still leaves its trials in the log
        log.info("%s: trial %d/%d (seed %d): %d/%d stages, %d steps, %.1f s", desc, i + 1,
                 ev.trials, t.seed, t.stages_passed, S, t.steps, t.wall_s)
    successes = [sum(t.stages_passed >= s for t in trials) for s in range(1, S + 1)]
    result = EvalResult(num_stages=S, trials=trials, successes=successes,
                        rates=[k / len(trials) for k in successes],
                        intervals=[wilson_interval(k, len(trials)) for k in successes],
                        wall_s=time.monotonic() - t0, training=dict(training or {}),
                        settings=dict(settings or {}))
    result.files["trials_csv"] = str(write_trials_csv(trials, S, out / TRIALS_FILE))
    result.files["table_md"] = str(write_table(result, out / "table.md", task=task))
    ends = stage_end_counts(trials, S)
    if any(sum(c.values()) for c in ends):
        result.files["stage_ends_png"] = str(plot_stage_ends({"": ends},
                                                             out / "stage_ends.png"))
    for t in trials:
        if t.frames:
            path = out / f"trial_{t.trial:02d}.{ev.video_format}"
            write_video(t.frames, path, fps=ev.fps, scale=image_scale)
            result.files[f"video_{t.trial}"] = str(path)
            result.files[f"trace_{t.trial}"] = str(write_trace_csv(
                t.trace, out / f"trial_{t.trial:02d}_trace.csv"))
    if run_dir is not None and (Path(run_dir) / QUERY_LOG).is_file():
        records = read_query_log(Path(run_dir) / QUERY_LOG)
        peaks = read_attempt_log(Path(run_dir) / ATTEMPT_LOG)
        png = plot_feedback(records, out / "feedback.png",
                            attempts=[r["outcome"] for r in peaks] or None)
        result.files["feedback_png"] = str(png)
        if any(not r.get("reverse") for r in peaks):
            result.files["attempt_peaks_png"] = str(plot_attempt_peaks(
                {"": peaks}, out / "attempt_peaks.png", alpha=cfg.alpha,
                queries={"": records}))
        result.files["queries_csv"] = str(write_query_csv(records, out / "queries.csv"))
    if run_dir is not None and (Path(run_dir) / CHECKPOINT).is_file():
        ck = load_checkpoint(Path(run_dir) / CHECKPOINT, "trainer checkpoint")
        goals, negatives = ck.get("goal_images", {}), ck.get("negative_images", {})
        if any(len(v) for v in [*goals.values(), *negatives.values()]):
            result.files["labels_png"] = str(plot_labels(goals, negatives,
                                                         out / "labels.png"))
    (out / "eval.json").write_text(json.dumps(result.to_json(), indent=2, default=str))
    result.files["eval_json"] = str(out / "eval.json")
    return result


def evaluate_checkpoint(run_dir: str | os.PathLike, env: Env, model: Model,
                        classifiers: Classifiers, planner: Planner, cfg: AlgorithmConfig,
                        out_dir: str | os.PathLike | None = None, task: str = "task",
                        settings: dict[str, Any] | None = None) -> EvalResult:
    """Eval only: load the trainer checkpoint's model and classifiers, then :func:`evaluate`."""
    ck = load_trained(run_dir, model, classifiers)
    c = ck["counters"]
    oracle_counts = ck["oracle"]["counts"]
    training = {"passes": int(c["pass"]), "attempts": int(c["total_attempts"]),
                "queries_success": int(oracle_counts["success"]),
                "queries_failure": int(oracle_counts["failure"]),
                "queries": int(oracle_counts["success"]) + int(oracle_counts["failure"]),
                "online_images": int(c["images"]),
                "manual_interventions": int(c["manual_interventions"]),
                "wall_time_s": float(ck["wall_s"]), "done_reason": ck["done_reason"] or None,
                "retrains": int(c["retrains"])}
    run_dir = Path(run_dir)
    return evaluate(env, model, classifiers, planner, cfg,
                    out_dir if out_dir is not None else run_dir / "eval",
                    training=training, run_dir=run_dir, task=task, settings=settings)


# ---------------------------------------------------------------------------------------------
# Writers
# ---------------------------------------------------------------------------------------------


def write_trials_csv(trials: list[TrialResult], num_stages: int, path: Path) -> Path:
    """The one ``trials.csv`` layout, for every method (written atomically)."""
    stages = range(1, num_stages + 1)
    cols = ["trial", "seed", "stages_passed", *[f"stage{s}" for s in stages],
            *[f"first_step{s}" for s in stages], "tries", "ends", "steps", "unrecoverable",
            "wall_s"]

    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(cols)
            for t in trials:
                first = t.first_step or [-1] * num_stages
                w.writerow([t.trial, t.seed, t.stages_passed, *[int(x) for x in t.stage_ok],
                            *first, " ".join(map(str, t.tries)), " ".join(t.ends), t.steps,
                            int(t.unrecoverable), f"{t.wall_s:.3f}"])

    return atomic_write(path, write)


def write_trace_csv(trace: list[dict[str, Any]], path: Path) -> Path:
    """A recorded trial's per-step trace (``TrialResult.trace``), written atomically."""
    cols = ["step", "goal", "score", "reached", "predicates"]

    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            w.writeheader()
            for row in trace:
                w.writerow({**row, "score": f"{row['score']:.4f}"})

    return atomic_write(path, write)


def format_table(rows: dict[str, EvalResult], task: str = "task",
                 supervision: str = "Human Demos") -> str:
    """Markdown in the layout of the paper's Table II: one row per method, a column per stage
    ("success up to and including stage i"), each cell ``rate`` and its Wilson interval."""
    if not rows:
        raise ValueError("format_table needs at least one result")
    S = max(r.num_stages for r in rows.values())
    head = ("| Supervision | Method | " + " | ".join(f"{task} stage {s}" for s in range(1, S + 1))
            + " |")
    sep = "|---|---|" + "---|" * S
    lines = [head, sep]
    for method, r in rows.items():
        cells = []
        for s in range(S):
            if s < r.num_stages:
                lo, hi = r.intervals[s]
                cells.append(f"{100 * r.rates[s]:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]")
            else:
                cells.append("")
        lines.append(f"| {supervision} | {method} | " + " | ".join(cells) + " |")
    n = {len(r.trials) for r in rows.values()}
    lines.append("")
    lines.append(f"Success rates up to and including each stage over {'/'.join(map(str, n))} "
                 "trials; brackets: 95% Wilson interval.")
    return "\n".join(lines) + "\n"


def write_table(result: EvalResult, path: Path, method: str = "AVID (ours)",
                task: str = "task") -> Path:
    path.write_text(format_table({method: result}, task=task))
    return path


def read_attempt_log(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The training's attempt log (one JSON record per stage attempt); [] without one."""
    path = Path(path)
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


_PEAK_MARKERS = {"failure": ("x", "asked: no"), "success": ("o", "asked: yes"),
                 "intervention": ("v", "reset by hand")}


_ASKED_AT_PEAK = {True: ("*", "asked at its peak: yes"), False: ("+", "asked at its peak: no")}


def plot_attempt_peaks(runs: dict[str, list[dict[str, Any]]], path: str | os.PathLike,
                       alpha: float, title: str = "Highest goal score per attempt",
                       queries: dict[str, list[dict[str, Any]]] | None = None) -> Path:
    """Highest C_goal reached in each forward attempt, per stage, one line per run.

    Shows what Fig. 5 cannot: whether the classifier stayed just below α (no feedback
    because the reward is too strict) or collapsed to 0 after "no" answers. Markers say
    how each attempt ended; an intervention before any score is marked at 0. With a run's
    query log in ``queries`` (same labels), the attempts whose best frame was shown to
    the person (``algorithm.query_peak_above``) are marked with the answer too: below α,
    those answers are all the feedback such a loop gets.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = sorted({int(r["stage"]) for recs in runs.values() for r in recs
                     if not r.get("reverse")})
    if not stages:
        raise ValueError("plot_attempt_peaks got no forward attempts")
    fig, axes = plt.subplots(len(stages), 1, figsize=(7, 2.4 * len(stages)), dpi=110,
                             squeeze=False)
    for ax, stage in zip(axes[:, 0], stages, strict=True):
        named: set[str] = set()  # the peak answers' legend entries, once a panel
        for label, recs in runs.items():
            fwd = [r for r in recs if int(r["stage"]) == stage and not r.get("reverse")]
            y = np.array([float(r.get("max_prob", np.nan)) for r in fwd])
            line, = ax.plot(np.arange(len(y)), y, "-", lw=1.2, label=label or None)
            for outcome, (marker, name) in _PEAK_MARKERS.items():
                idx = [i for i, r in enumerate(fwd) if r["outcome"] == outcome]
                ys = [y[i] if np.isfinite(y[i]) else 0.0 for i in idx]
                ax.plot(idx, ys, marker, color=line.get_color(), ms=5, ls="none",
                        label=name if label == next(iter(runs)) else None)
            at = {int(r["attempt"]): i for i, r in enumerate(fwd) if "attempt" in r}
            asked = [q for q in (queries or {}).get(label, []) if q.get("kind") == "peak"
                     and int(q.get("stage", -1)) == stage and not q.get("reverse")
                     and int(q["attempt"]) in at]
            for answer, (marker, name) in _ASKED_AT_PEAK.items():
                idx = [at[int(q["attempt"])] for q in asked if bool(q["answer"]) == answer]
                if not idx:
                    continue
                ax.plot(idx, [y[i] for i in idx], marker, color=line.get_color(), ms=8,
                        ls="none", label=None if name in named else name)
                named.add(name)
        ax.axhline(alpha, color="k", ls=":", lw=1, label=f"α = {alpha:g}")
        ax.set_ylim(-0.03, 1.03)
        ax.set_ylabel(f"highest C_{stage}")
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    axes[0, 0].set_title(title, fontsize=10)
    axes[-1, 0].set_xlabel("forward attempt at the stage")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


_END_COLOURS = ("#2e7d32", "#ef9a9a", "#c62828", "#81c784", "#ffcc80", "#9e9e9e", "#424242")


def plot_stage_ends(runs: dict[str, list[dict[str, int]]], path: str | os.PathLike,
                    title: str = "How the trials left each stage") -> Path:
    """:func:`stage_end_counts` as pictures: a panel per stage some run entered, a bar per
    run (label), split by :data:`STAGE_END_ROWS` (greens: held; reds: a stop that was not;
    grey: never reached in the tries; black: unrecoverable)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = sorted({i for counts in runs.values() for i, c in enumerate(counts)
                     if sum(c.values())})
    if not stages:
        raise ValueError("plot_stage_ends got no trial that entered a stage")
    height = 1.3 + 0.35 * len(runs) * len(stages) + 0.6 * len(stages)  # inches
    fig, axes = plt.subplots(len(stages), 1, figsize=(7.5, height), dpi=110, squeeze=False)
    labels = list(runs)
    for ax, stage in zip(axes[:, 0], stages, strict=True):
        left = np.zeros(len(labels))
        for row, colour in zip(STAGE_END_ROWS, _END_COLOURS, strict=True):
            width = np.array([runs[k][stage][row] if stage < len(runs[k]) else 0
                              for k in labels], dtype=float)
            ax.barh(np.arange(len(labels)), width, left=left, color=colour,
                    label=row if stage == stages[0] else None)
            for y, (x0, w) in enumerate(zip(left, width, strict=True)):
                if w:
                    ax.text(x0 + w / 2, y, f"{int(w)}", ha="center", va="center", fontsize=7)
            left += width
        ax.set_yticks(np.arange(len(labels)), [k or "trials" for k in labels], fontsize=8)
        ax.invert_yaxis()
        ax.set_ylabel(f"stage {stage + 1}")
    axes[-1, 0].set_xlabel("trials that entered the stage")
    axes[0, 0].set_title(title, fontsize=10)
    fig.legend(fontsize=7, loc="lower center", ncol=4, bbox_to_anchor=(0.5, 0.0))
    fig.tight_layout(rect=(0, 0.55 / height, 1, 1))  # the legend's half inch below
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def feedback_proportions(records: list[dict[str, Any]], attempts: list[str] | int,
                         window: int = 10) -> dict[str, np.ndarray]:
    """Per attempt: success / failure / no-feedback proportions over the last ``window``.

    ``attempts`` is the per-attempt outcome list of the attempt log or, from a query log
    alone, the number of attempts (attempts without an ``"attempt"``-kind query count as
    no feedback; EXPLORE queries are not attempts and are left out, as in Fig. 5). A
    ``"peak"`` question (``query_peak_above``) is its attempt's feedback where the attempt
    had none: the person answered about that attempt's best frame.
    """
    if isinstance(attempts, int):
        outcome = ["none"] * attempts
        for r in records:
            if r.get("kind", "attempt") == "attempt" and 0 <= r["attempt"] < attempts:
                outcome[r["attempt"]] = "success" if r["answer"] else "failure"
    else:
        outcome = ["none" if o == "intervention" else o for o in attempts]
    for r in records:
        if r.get("kind") == "peak" and 0 <= r["attempt"] < len(outcome) \
                and outcome[r["attempt"]] == "none":
            outcome[r["attempt"]] = "success" if r["answer"] else "failure"
    n = len(outcome)
    out = {k: np.zeros(n) for k in ("success", "failure", "none")}
    for i in range(n):
        win = outcome[max(0, i - window + 1): i + 1]
        for k in out:
            out[k][i] = win.count(k) / len(win)
    return out


def plot_feedback(records: list[dict[str, Any]], path: str | os.PathLike,
                  attempts: list[str] | int | None = None, window: int = 10,
                  title: str = "Feedback during training") -> Path:
    """The Fig. 5 analogue: stacked proportions of feedback types over attempts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if attempts is None:
        attempts = 1 + max((r["attempt"] for r in records), default=-1)
    props = feedback_proportions(records, attempts, window)
    n = len(props["success"])
    x = np.arange(1, n + 1)
    fig, ax = plt.subplots(figsize=(6, 2.6), dpi=120)
    if n:
        ax.stackplot(x, props["success"], props["failure"], props["none"],
                     labels=["success", "failure", "no feedback"],
                     colors=["#4caf50", "#e53935", "#bdbdbd"])
    presses = sum(1 for _ in records)
    ax.set_xlim(1, max(1, n))
    ax.set_ylim(0, 1)
    ax.set_xlabel("robot stage attempts")
    ax.set_ylabel(f"proportion (last {window})")
    ax.set_title(f"{title}: {presses} queries")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def write_video(frames: list[np.ndarray], path: str | os.PathLike, fps: int = 10,
                scale: int = 4) -> Path:
    """Frames uint8 [H, W, 3] as GIF or MP4 (by suffix), upscaled ``scale``× for viewing."""
    import imageio

    if not frames:
        raise ValueError("write_video got no frames")
    path = Path(path)
    arr = np.stack([np.asarray(f, dtype=np.uint8) for f in frames])
    if scale > 1:
        arr = arr.repeat(scale, axis=1).repeat(scale, axis=2)
    if path.suffix == ".gif":
        imageio.mimsave(path, list(arr), duration=1000.0 / fps, loop=0)
    elif path.suffix == ".mp4":
        h, w = arr.shape[1:3]
        arr = arr[:, : h - h % 16 or h, : w - w % 16 or w]
        imageio.mimsave(path, list(arr), fps=fps, macro_block_size=1)
    else:
        raise ValueError(f"video format must be .gif or .mp4, got {path.suffix!r}")
    return path


_LABEL_BORDERS = {True: (46, 125, 50), False: (198, 40, 40)}  # "yes" green, "no" red


def label_grid(images: list[np.ndarray], positive: bool, columns: int = 12,
               border: int = 2) -> np.ndarray:
    """uint8 [H', W', 3]: ``images`` (uint8 [H, W, 3]) in rows of ``columns``, each framed
    green (a "yes": a goal image) or red (a "no": a labelled negative)."""
    if not images:
        raise ValueError("label_grid got no images")
    colour = np.array(_LABEL_BORDERS[positive], dtype=np.uint8)
    tiles = []
    for im in images:
        im = np.asarray(im, dtype=np.uint8)
        if im.ndim != 3 or im.shape[-1] != 3:
            raise ValueError(f"label_grid takes uint8 [H, W, 3] images, got {im.shape}")
        tile = np.empty((im.shape[0] + 2 * border, im.shape[1] + 2 * border, 3), np.uint8)
        tile[:] = colour
        tile[border:border + im.shape[0], border:border + im.shape[1]] = im
        tiles.append(tile)
    blank = np.full_like(tiles[0], 255)
    tiles += [blank] * (-len(tiles) % columns)
    rows = [np.concatenate(tiles[i:i + columns], axis=1) for i in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)


def plot_labels(goal_images: dict[Any, Any], negative_images: dict[Any, Any],
                path: str | os.PathLike, last: int = 24, columns: int = 12) -> Path:
    """The frames the person labelled, one panel per stage: the goal images ("yes",
    green) and labelled negatives ("no", red) Algorithm 1 added to C_stage, the last
    ``last`` of each in the order answered. Fig. 5 counts the answers; this shows what
    they were about (a "no" on closed fingers beside the cup is not one on an empty
    table). ``*_images``: stage -> uint8 [N, H, W, 3] (a tensor or a list of frames)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def frames(store: dict[Any, Any], stage: int) -> list[np.ndarray]:
        v = store.get(stage, store.get(str(stage), []))
        return [np.asarray(f, dtype=np.uint8) for f in list(v)]

    stages = sorted({int(s) for s in [*goal_images, *negative_images]})
    stages = [s for s in stages if frames(goal_images, s) or frames(negative_images, s)]
    if not stages:
        raise ValueError("plot_labels got no labelled images")
    panels = []
    for stage in stages:
        yes, no = frames(goal_images, stage), frames(negative_images, stage)
        blocks = [label_grid(ims[-last:], positive, columns=min(columns, len(ims[-last:])))
                  for positive, ims in ((True, yes), (False, no)) if ims]
        width = max(b.shape[1] for b in blocks)
        gap = np.full((4, width, 3), 255, np.uint8)
        parts = [np.pad(b, ((0, 0), (0, width - b.shape[1]), (0, 0)), constant_values=255)
                 for b in blocks]
        grid = np.concatenate([x for b in parts for x in (b, gap)][:-1], axis=0)
        shown = (f" (the last {last})" if max(len(yes), len(no)) > last else "")
        panels.append((grid, f"C_{stage}: {len(yes)} yes (green), {len(no)} no (red){shown}"))
    heights = [g.shape[0] for g, _ in panels]
    width_px = max(g.shape[1] for g, _ in panels)
    fig, axes = plt.subplots(len(panels), 1, dpi=100, squeeze=False,
                             figsize=(max(4.0, 2 * width_px / 100),
                                      sum(2 * h / 100 + 0.35 for h in heights)),
                             gridspec_kw={"height_ratios": heights})
    for ax, (grid, title) in zip(axes[:, 0], panels, strict=True):
        ax.imshow(grid, interpolation="nearest")
        ax.set_title(title, fontsize=9, loc="left")
        ax.axis("off")
    fig.tight_layout()
    path = Path(path)
    save_figure(fig, path)
    plt.close(fig)
    return path
