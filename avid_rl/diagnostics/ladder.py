"""``avid-rl job=diagnose``: the diagnostic ladder that says which component fails.

Four rungs, each scored by the one evaluation stage machine
(:func:`avid_rl.learning.evaluate.evaluate_policy`: per-stage cumulative success, strict
predicates, the same forward/reset tries, the same trial seeds, 95 % Wilson intervals):

1. ``sim_planning`` — CEM over copies of the true physics state with a privileged shaped
   reward, the predicates as the "classifier" (:mod:`avid_rl.diagnostics.sim_cem`): can the
   RL loop's planner settings solve a stage by planning at all?
2. ``privileged_reward`` — the trained world model and the configured latent planner, with
   stage classifiers trained on the simulator's stage labels of all robot frames: the reward
   is as good as a latent classifier can be. Diagnostic only; never one of AVID's rows.
   With ``classifier.train.approach_positives`` > 0 they also take AVID's soft approach
   labels, on the scripted robot demos' frames before each stage's onset. With
   ``diagnose.waypoint=at_cup`` (coffee) stage 1 is planned in two legs: first towards a
   privileged classifier of the open fingers around the standing cup, then towards C_1;
   ``diagnose.waypoint=[above_cup,at_cup]`` comes down onto the cup from above first.
3. ``oracle_translation`` — all of AVID (Algorithm 1 with the sim oracle, then evaluation)
   with ``translator=oracle`` (perfect translation).
4. ``avid`` — AVID with the configured translator.

The rung at which success drops names the component to fix; each rung also reports what
explains it (world-model prediction error, classifier precision/recall on held-out
episodes, the highest classifier score per attempt, key presses, retrainings). Outputs in
the run folder: ``ladder.md``, ``ladder.csv``, ``ladder.json``, ``ladder.png`` and one folder
per rung.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from tqdm.auto import tqdm

from avid_rl import keys
from avid_rl.diagnostics.placed import STATE_KEYS as PLACED_STATE
from avid_rl.learning.evaluate import EvalResult, LatentStagePolicy, evaluate_policy
from avid_rl.learning.stagewise import classifier_prob, plan_action

WAYPOINT_STATE = (*PLACED_STATE, "slot_pos")  # what waypoint_labels reads

log = logging.getLogger("avid_rl")

RUNGS = ("sim_planning", "privileged_reward", "oracle_translation", "avid")
TITLES = {
    "sim_planning": "1. planning in the true simulator (privileged reward)",
    "privileged_reward": "2. learned model, privileged classifiers",
    "oracle_translation": "3. AVID, perfect translation (translator=oracle)",
    "avid": "4. AVID",
}
HELD_OUT_EVERY = 5  # privileged classifiers: every 5th episode of each dataset is held out
MainJob = Callable[[DictConfig], Any]  # AVID's main job on a config (avid_rl.jobs.run_avid)


# --------------------------------------------------------------------------- validation
def check_diagnose_config(cfg: DictConfig) -> tuple[list[str], Path | None]:
    """The rungs to run and the AVID run to reuse, validated before anything is written."""
    d = cfg.diagnose
    rungs = list(d.rungs)
    unknown = [r for r in rungs if r not in RUNGS]
    if unknown or not rungs:
        raise ValueError(f"diagnose.rungs: unknown rung(s) {unknown or rungs!r}; choose from "
                         f"{list(RUNGS)}")
    if int(d.trials) < 1:
        raise ValueError(f"diagnose.trials must be >= 1, got {d.trials}")
    sources = list(d.get("privileged_positives", ROBOT_DATASETS))
    if not sources or any(s not in ROBOT_DATASETS for s in sources):
        raise ValueError(f"diagnose.privileged_positives: {sources!r}; choose one or both of "
                         f"{list(ROBOT_DATASETS)}")
    start = str(d.get("start", "default"))
    from avid_rl.sim import settings_for

    if start not in settings_for(str(cfg.task.name)):
        raise ValueError(f"diagnose.start={start!r}: not a setting of task "
                         f"{cfg.task.name!r}; choose from {settings_for(str(cfg.task.name))}")
    if start != "default" and set(rungs) - {"sim_planning", "privileged_reward"}:
        raise ValueError(f"diagnose.start={start!r} moves the start of the privileged rungs "
                         f"only; AVID's rungs keep its evaluation's start: run it with "
                         f"diagnose.rungs=[sim_planning,privileged_reward] or a part of it")
    waypoints = waypoint_names(d.get("waypoint"))
    if waypoints:
        shown = d.get("waypoint")
        unknown = [w for w in waypoints if w not in WAYPOINTS]
        if unknown:
            raise ValueError(f"diagnose.waypoint={shown!r}: {unknown} unknown; choose from "
                             f"{sorted(WAYPOINTS)} (one, or a list in the order to pass "
                             f"them), or null")
        for w in waypoints:
            task = WAYPOINTS[w]["task"]
            if str(cfg.task.name) != task:
                raise ValueError(f"diagnose.waypoint={w!r} is a waypoint of task {task!r}, "
                                 f"not of task {cfg.task.name!r}")
        if len(set(waypoints)) != len(waypoints):
            raise ValueError(f"diagnose.waypoint={shown!r} names a waypoint twice")
        if len({WAYPOINTS[w]["stage"] for w in waypoints}) > 1:
            raise ValueError(f"diagnose.waypoint={shown!r}: a chain of waypoints leads to "
                             f"one stage; these lead to different ones")
        weight = d.get("waypoint_weight")
        if weight is not None and not 0.0 < float(weight) < 1.0:
            raise ValueError(f"diagnose.waypoint_weight={weight!r}: the waypoint's worth "
                             f"against the stage's, in (0, 1), or null for two legs")
        if weight is not None and len(waypoints) > 1:
            raise ValueError(f"diagnose.waypoint_weight={weight!r} mixes one waypoint into "
                             f"the stage's reward; a chain {waypoints} is planned in legs "
                             f"only: drop the weight or name one waypoint")
        wp_alpha = d.get("waypoint_alpha")
        if wp_alpha is not None and not 0.0 < float(wp_alpha) < 1.0:
            raise ValueError(f"diagnose.waypoint_alpha={wp_alpha!r}: the waypoint's C that "
                             f"counts as passed, in (0, 1), or null for algorithm.alpha")
        waypoint_radius(cfg)  # a bad window fails here, before anything is written
        frames = d.get("waypoint_frames", 0)
        if not isinstance(frames, int) or isinstance(frames, bool) or frames < 0:
            raise ValueError(f"diagnose.waypoint_frames={frames!r}: how many frames with the "
                             f"fingers placed near the cup to add to the waypoints' "
                             f"classifiers, an int >= 0")
        off_cup = [w for w in waypoints if w not in CUP_WAYPOINTS]
        if frames and off_cup:
            raise ValueError(f"diagnose.waypoint_frames={frames} places the fingers near the "
                             f"standing cup, which {off_cup} is not about: drop one of them")
        rounds = _int_in(d, "waypoint_refine", 0, 0, 10,
                         "rounds of refining the waypoints' classifiers on the planner's "
                         "passes (each round has 1,000 seeds of its own from 80000)")
        _int_in(d, "waypoint_refine_trials", 10, 1, 1000, "trials per refinement round")
        if rounds and weight is not None:
            raise ValueError(f"diagnose.waypoint_refine={rounds} refines the legs' pass test; "
                             f"with diagnose.waypoint_weight={weight!r} nothing passes a "
                             f"waypoint: drop one of them")
        if "privileged_reward" not in rungs:
            raise ValueError(f"diagnose.waypoint={shown!r} changes rung 2's planning only; "
                             f"add privileged_reward to diagnose.rungs or drop it")
    elif d.get("waypoint_radius") is not None:
        raise ValueError("diagnose.waypoint_radius sizes a waypoint's window; name a waypoint "
                         "(diagnose.waypoint=at_cup) or drop it")
    elif int(d.get("waypoint_frames", 0) or 0) > 0:
        raise ValueError("diagnose.waypoint_frames sharpens the waypoints' classifiers; name "
                         "a waypoint (diagnose.waypoint=at_cup) or drop it")
    elif int(d.get("waypoint_refine", 0) or 0) > 0:
        raise ValueError("diagnose.waypoint_refine refines the waypoints' classifiers; name "
                         "a waypoint (diagnose.waypoint=at_cup) or drop it")
    refine = _int_in(d, "refine", 0, 0, 10,
                     "rounds of refining rung 2's stage classifiers on the planner's passes")
    _int_in(d, "refine_trials", 10, 1, 1000, "trials per refinement round")
    for wrapper in ("guard", "waypoint_weight"):
        if refine and d.get(wrapper) is not None:
            raise ValueError(f"diagnose.refine={refine} refits the stage classifiers that "
                             f"diagnose.{wrapper} wraps; drop one of them")
    if refine and "privileged_reward" not in rungs:
        raise ValueError(f"diagnose.refine={refine} refines rung 2's classifiers only; add "
                         f"privileged_reward to diagnose.rungs or drop it")
    imagined = _int_in(d, "imagined_labels", 0, 0, 16,
                       "how many steps of the world model's imagined rollouts rung 2's "
                       "classifiers also train on (0: none)")
    if imagined and "privileged_reward" not in rungs:
        raise ValueError(f"diagnose.imagined_labels={imagined} trains rung 2's classifiers "
                         f"only; add privileged_reward to diagnose.rungs or drop it")
    guard = d.get("guard")
    if guard is not None:
        if isinstance(guard, bool) or not isinstance(guard, (int, float)) or not guard > 0:
            raise ValueError(f"diagnose.guard={guard!r}: the weight of log C_up (the cup has "
                             f"not fallen over) in rung 2's planning rewards, a number > 0, "
                             f"or null")
        if "privileged_reward" not in rungs:
            raise ValueError(f"diagnose.guard={guard!r} changes rung 2's planning only; add "
                             f"privileged_reward to diagnose.rungs or drop it")
    from_run = Path(d.from_run) if d.get("from_run") else None
    if from_run is not None and not (from_run / "train" / "checkpoint.pt").is_file():
        raise FileNotFoundError(
            f"diagnose.from_run={str(from_run)!r} has no trained components (no "
            f"train/checkpoint.pt): point it at a finished main-job run folder or drop it")
    return rungs, from_run


def _int_in(d: Any, key: str, default: int, lo: int, hi: int, meaning: str) -> int:
    """``diagnose.<key>`` (null: ``default``) checked to be an int in [lo, hi]."""
    value = d.get(key, default)
    value = default if value is None else value
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        raise ValueError(f"diagnose.{key}={value!r}: {meaning}, an int in [{lo}, {hi}]")
    return value


def _ladder_algorithm(cfg: DictConfig) -> Any:
    """AVID's Algorithm 1 config with the ladder's trial count (the same seeds)."""
    from avid_rl.runs.components import algorithm_cfg

    algo = algorithm_cfg(cfg)
    algo.eval.trials = int(cfg.diagnose.trials)
    algo.eval.videos = int(cfg.diagnose.videos)
    return algo


def _eval_env(cfg: DictConfig, setting: str = "default") -> Any:
    """The robot env AVID's evaluation uses (same seed), behind the stage machine's Env;
    ``setting`` is where each try starts (``diagnose.start``, the privileged rungs only)."""
    from avid_rl.envs.avid_env import make_env
    from avid_rl.runs.components import SimRobot

    return SimRobot(make_env(cfg, "robot", setting=setting, seed=int(cfg.seed) + 1))


# ------------------------------------------------------------------------ labelled frames
def stage_labels(frames: Any) -> torch.Tensor:
    """bool ``[N, S+1]``: column 0 "no predicate holds" (stage 0), column s stage s's."""
    predicates = frames.get(keys.STATE).get("predicates").bool()
    return torch.cat([~predicates.any(-1, keepdim=True), predicates], -1)


APPROACH = "ladder_approach"  # float [N, S+1]: the soft approach label of each frame (0: none)
POSITIVE_OK = "ladder_positive_ok"  # bool [N]: the frame's dataset may give positives
ROBOT_DATASETS = ("robot_random", "robot_demos")


def approach_labels(frames: Any, num_stages: int, window: int, decay: float,
                    scale: float = 1.0) -> torch.Tensor:
    """float ``[N, S+1]``: ``scale * decay**k`` on the frames ``k`` = 1..``window`` steps
    before each stage-s onset mark (``keys.INSTRUCTION``) of their episode, 0 elsewhere.

    The same soft labels AVID's classifiers give the translated demos' approach
    (``classifier.train.approach_*``), here on the robot's own scripted demos, so rung 2's
    reward has the slope rung 3's would have. ``window=0`` gives all zeros (the paper)."""
    n = frames.shape[0]
    out = torch.zeros(n, num_stages + 1)
    if window <= 0:
        return out
    marks, episode = frames.get(keys.INSTRUCTION), frames.get(keys.EPISODE)
    step = frames.get(keys.STEP)
    for i in torch.nonzero(marks >= 1).flatten().tolist():
        before = step[i] - step
        near = (episode == episode[i]) & (before >= 1) & (before <= window)
        label = scale * decay ** before[near].float()
        s = int(marks[i])
        out[near, s] = torch.maximum(out[near, s], label)
    return out


# Waypoints of rung 2 (``diagnose.waypoint``): a pose on the way to a stage, which a
# privileged classifier scores so the planner has a nearer goal before the stage's own.
# at_cup: the open fingers around the standing cup, not holding it (reach's stage 1, from
# where rung 2 lifts the cup), before coffee's stage 1; above_cup: the fingers over the
# standing cup's axis, the pads just over its rim (where the scripted demos stop before
# coming down), so that [above_cup, at_cup] comes down onto the cup from above; over_slot:
# the cup held over the machine's slot, its axis within the window of the slot's and its
# bottom where cup_over_slot's random data holds it (0.5-6 cm over the tray), before
# coffee's stage 2, from where letting go puts the cup in the slot
WAYPOINTS = {"at_cup": {"task": "coffee", "stage": 1},
             "above_cup": {"task": "coffee", "stage": 1},
             "over_slot": {"task": "coffee", "stage": 2}}
CUP_WAYPOINTS = ("at_cup", "above_cup")  # windows over the standing cup (placed frames)


def waypoint_names(value: Any) -> list[str]:
    """``diagnose.waypoint`` as the list of waypoints to pass in order: null -> [], a
    name -> [name], a list -> its names."""
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    return [str(v) for v in value]


def waypoint_height(waypoint: str) -> tuple[float, float]:
    """The tcp's height window (m above the cup's bottom) of a waypoint over the cup's axis."""
    from avid_rl.sim.tasks.reach import ABOVE_CUP_HEIGHT, AT_CUP_HEIGHT

    if waypoint not in WAYPOINTS:
        raise ValueError(f"unknown waypoint {waypoint!r}; choose from {sorted(WAYPOINTS)}")
    if waypoint not in CUP_WAYPOINTS:
        raise ValueError(f"waypoint {waypoint!r} has no window over the standing cup; "
                         f"those that do: {list(CUP_WAYPOINTS)}")
    return {"at_cup": AT_CUP_HEIGHT, "above_cup": ABOVE_CUP_HEIGHT}[waypoint]


WAYPOINT_RADIUS_RANGE = (0.005, 0.06)  # m: the windows diagnose.waypoint_radius may ask for


def waypoint_radius(cfg: DictConfig) -> float:
    """How far (m, xy) from the cup's axis the tcp may be inside a waypoint's window:
    ``diagnose.waypoint_radius``, or reach's AT_CUP_RADIUS (2 cm, the lab's fingers'
    clearance) when null. A gripper that clears the cup by more (``task.sim.finger_open``,
    ``finger_width``) can be given a window as wide as the descent it forgives."""
    from avid_rl.sim.tasks.reach import AT_CUP_RADIUS

    value = cfg.diagnose.get("waypoint_radius")
    if value is None:
        return AT_CUP_RADIUS
    lo, hi = WAYPOINT_RADIUS_RANGE
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value <= hi:
        raise ValueError(f"diagnose.waypoint_radius={value!r}: the tcp's largest distance "
                         f"(m) from the cup's axis inside a waypoint's window, a number in "
                         f"[{lo}, {hi}], or null for {AT_CUP_RADIUS}")
    return float(value)


def waypoint_labels(frames: Any, waypoint: str, radius: float | None = None) -> torch.Tensor:
    """bool ``[N]``: the frames where ``waypoint`` holds, from their simulator state (the
    tcp, or for ``over_slot`` the held cup's axis, within ``radius`` of the cup's, or the
    slot's, axis; None: AT_CUP_RADIUS)."""
    from avid_rl.sim.tasks.coffee import OVER_SLOT_Z
    from avid_rl.sim.tasks.reach import AT_CUP_RADIUS, fingers_at_cup

    st = frames.get(keys.STATE)
    radius = AT_CUP_RADIUS if radius is None else float(radius)
    if waypoint == "over_slot":
        cup, slot = st.get("cup_pos"), st.get("slot_pos")
        above = cup[:, 2] - slot[:, 2]
        return ((st.get("cup_grasped").reshape(-1) > 0.5)
                & ((cup[:, :2] - slot[:, :2]).norm(dim=-1) <= radius)
                & (above >= OVER_SLOT_Z[0]) & (above <= OVER_SLOT_Z[1]))
    height = waypoint_height(waypoint)
    at = fingers_at_cup(st.get("ee_pos").numpy(), st.get("cup_pos").numpy(),
                        st.get("cup_upright").reshape(-1).numpy(), height, radius)
    held = st.get("cup_grasped").reshape(-1) > 0.5
    return torch.as_tensor(at) & ~held


def waypoint_classifier(cfg: DictConfig, frames: Any, waypoint: str, encode: Callable,
                        placed: Any = None) -> Any:
    """One privileged classifier (head 1) of ``waypoint`` on robot frames: its frames are
    the positives, all others (at most 4,000) the negatives; ``classifier.build`` sizes it.
    ``placed`` (frames with the fingers placed near the cup, :mod:`.placed`) adds its own
    positives and negatives, all of them."""
    radius = waypoint_radius(cfg)
    labels = waypoint_labels(frames, waypoint, radius)
    if not bool(labels.any()):
        raise ValueError(f"diagnose.waypoint={waypoint!r}: no robot frame holds it, so rung 2 "
                         f"has no positives for it")
    extra = None if placed is None else (placed, waypoint_labels(placed, waypoint, radius))
    return _one_head_classifier(cfg, frames, labels, encode, extra)


def cup_up_labels(frames: Any) -> torch.Tensor:
    """bool ``[N]``: the cup has not fallen over (its axis within 60 degrees of vertical,
    held or not), from the simulator's state."""
    from avid_rl.sim.tasks import TOPPLED_COS

    return frames.get(keys.STATE).get("cup_upright").reshape(-1) >= TOPPLED_COS


def guard_classifier(cfg: DictConfig, frames: Any, encode: Callable) -> Any:
    """The privileged classifier (head 1) of "the cup has not fallen over" that
    ``diagnose.guard`` adds to rung 2's planning rewards."""
    labels = cup_up_labels(frames)
    if bool(labels.all()) or not bool(labels.any()):
        raise ValueError("diagnose.guard needs robot frames with the cup fallen over and "
                         "standing; this data holds only one of them")
    return _one_head_classifier(cfg, frames, labels, encode)


def _one_head_classifier(cfg: DictConfig, frames: Any, labels: torch.Tensor, encode: Callable,
                         extra: tuple[Any, torch.Tensor] | None = None) -> Any:
    """A privileged classifier (head 1) with ``labels``' frames as positives and the others
    (at most 4,000) as negatives, plus all of ``extra`` = (frames, their labels)."""
    from hydra.utils import instantiate

    clf = instantiate(cfg.classifier.build, num_stages=1)
    clf.other_positives_as_negatives = False
    pixels = frames.get(keys.PIXELS)
    neg = (~labels).nonzero().squeeze(-1)
    g = torch.Generator().manual_seed(int(cfg.seed))
    if len(neg) > 4000:
        neg = neg[torch.randperm(len(neg), generator=g)[:4000]]
    clf.add_positives(1, pixels[labels])
    clf.add_negatives(1, pixels[neg])
    if extra is not None:
        more, inside = extra
        if bool(inside.any()):
            clf.add_positives(1, more.get(keys.PIXELS)[inside])
        if bool((~inside).any()):
            clf.add_negatives(1, more.get(keys.PIXELS)[~inside])
    clf.fit(encode=encode, steps=int(cfg.classifier.train.steps), stages=[1])
    return clf


class Guarded:
    """Classifiers whose planning reward also asks that the cup stay up: ``log_prob`` adds
    ``weight * log C_up`` (head 1 of ``guard``) to every head's, so a rollout the model
    predicts ends with the cup fallen over scores lower than one that leaves it standing;
    ``prob`` (the stop and pass tests) is the classifiers' own. Rung 2 only."""

    def __init__(self, classifiers: Any, guard: Any, weight: float) -> None:
        self.classifiers, self.guard, self.weight = classifiers, guard, float(weight)

    def log_prob(self, latents: torch.Tensor, stage: int) -> torch.Tensor:
        return (self.classifiers.log_prob(latents, stage)
                + self.weight * self.guard.log_prob(latents, 1))

    def prob(self, latents: torch.Tensor, stage: int) -> torch.Tensor:
        return self.classifiers.prob(latents, stage)


class _WithWaypoint:
    """C_stage's log-probability as ``log(C_stage + w C_waypoint)``: the planner's reward
    for ``stage`` with a waypoint worth ``w`` of the stage (the stage's C alone elsewhere)."""

    def __init__(self, classifiers: Any, waypoint: Any, stage: int, weight: float) -> None:
        self.classifiers, self.waypoint = classifiers, waypoint
        self.stage, self.log_weight = int(stage), math.log(weight)

    def log_prob(self, latents: torch.Tensor, stage: int) -> torch.Tensor:
        own = self.classifiers.log_prob(latents, stage)
        if int(stage) != self.stage:
            return own
        return torch.logaddexp(own, self.log_weight + self.waypoint.log_prob(latents, 1))


class WaypointStagePolicy(LatentStagePolicy):
    """AVID's latent policy with waypoints before one stage, in one of two ways.

    ``weight=None`` (legs): each MPC segment towards ``stage`` plans on ``log C`` of the
    first waypoint until its C > α, then on the next one's, and so on, then on the stage's
    own classifier for the rest of the segment. ``weight=w`` (one waypoint only): one
    reward, ``log(C_stage + w C_waypoint)``, so the waypoint pulls where the stage's C is
    flat and the stage's C wins where it rises. The stop test always reads the stage's own
    C. Counts the segments, and per waypoint the ones that passed it by its classifier
    and, from the simulator's state (a diagnostic only, never a decision), those where it
    truly held."""

    def __init__(self, model: Any, classifiers: Any, planner: Any, action_dim: int,
                 waypoints: dict[str, Any], stage: int, alpha: float,
                 weight: float | None = None, radius: float | None = None) -> None:
        super().__init__(model, classifiers, planner, action_dim)
        self.radius = radius  # the waypoints' window (m from the cup's axis), for the counts
        if not waypoints:
            raise ValueError("WaypointStagePolicy needs at least one waypoint")
        self.waypoints = dict(waypoints)  # name -> its classifier (head 1), in order
        self.stage, self.alpha = int(stage), float(alpha)
        self.weight = None if weight is None else float(weight)
        if self.weight is not None:
            if len(self.waypoints) != 1:
                raise ValueError(f"weight={weight} mixes one waypoint into the stage's "
                                 f"reward, got {list(self.waypoints)}")
            self.classifiers = _WithWaypoint(classifiers, next(iter(self.waypoints.values())),
                                             stage, self.weight)
            self.scores = classifiers  # the stop test's C: the stage's own
        self.leg: int | None = None  # the waypoint this segment plans to; None: no step yet
        self.counts = {"segments": 0, "passed": dict.fromkeys(self.waypoints, 0),
                       "passed_truly": dict.fromkeys(self.waypoints, 0)}
        # frames at each pass (pixels, state), while a list: refine_waypoints' mining
        self.pass_frames: list[tuple[torch.Tensor, dict[str, Any]]] | None = None

    def reset(self) -> None:
        super().reset()
        self.leg = None

    def prob(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> float:
        scores = self.scores if self.weight is not None else self.classifiers
        return classifier_prob(scores, self._latent(pixels, state), stage)

    def act(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> torch.Tensor:
        if stage == self.stage:
            if self.leg is None:
                self.counts["segments"] += 1
                self.leg = 0
            names = list(self.waypoints)
            while self.leg < len(names):
                name = names[self.leg]
                latent = self._latent(pixels, state)
                if classifier_prob(self.waypoints[name], latent, 1) <= self.alpha:
                    if self.weight is None:
                        return plan_action(self.planner, self.waypoints[name], latent, 1,
                                           self.action_dim)
                    break  # one reward: the stage's C with the waypoint mixed in
                self.counts["passed"][name] += 1
                self.counts["passed_truly"][name] += int(self._holds(state, name))
                if self.pass_frames is not None:  # copies: the env may reuse its buffers
                    self.pass_frames.append((torch.as_tensor(pixels).clone(), {
                        k: torch.as_tensor(state[k]).reshape(-1).float().clone()
                        for k in WAYPOINT_STATE if k in state}))
                self.leg += 1
                if self.weight is None:
                    self.planner.reset()  # the next goal: plan afresh, no warm start
        return super().act(pixels, state, stage)

    def _holds(self, state: dict[str, Any], name: str) -> bool:
        from tensordict import TensorDict

        one = TensorDict({keys.STATE: TensorDict(
            {k: torch.as_tensor(state[k]).reshape(1, -1) for k in WAYPOINT_STATE
             if k in state}, [1])}, [1])
        return bool(waypoint_labels(one, name, self.radius)[0])


RELEASE_CLOSURE = 0.05  # a drop where the fingers' closure fell by more: the policy let go
CUP_FIRST_TASKS = ("coffee", "reach")  # stage 1 is at the standing cup: ClosestToCup's


class ClosestToCup:
    """A rung-2 policy, unchanged, that records from the simulator's state (a diagnostic
    only, never a decision) how close each trial's tcp comes to the cup's grasp point
    while the policy works towards stage 1 (``closest``, m, one entry a trial): how far the
    approach carries the fingers when the stage is not done. With ``alpha`` it also records
    the cup at the first frame of each trial where C_1 passes alpha (``first_stops``: None
    if it never does, else "done" / "held" (in the pads, stage 1 not yet done) / "free"):
    whether the stop test ends grasps before the lift counts. ``knock_causes`` reads each
    trial's recorded states (``history``) for what the fingers did as a knocked-over cup
    began to fall."""

    def __init__(self, policy: Any, alpha: float | None = None) -> None:
        self.policy = policy
        self.alpha = alpha
        self.closest: list[float] = []
        self.first_stops: list[str | None] = []
        # per trial, per step before an action: (tcp xyz, cup bottom xyz, cup axis z, held,
        # the fingers' closure: 0 open .. 1 touching; nan where the state has no "grip")
        self.history: list[list[tuple[np.ndarray, np.ndarray, float, bool, float]]] = []

    def reset(self) -> None:
        self.policy.reset()

    def reseed(self, seed: int) -> None:
        self.policy.reseed(seed)  # a trial starts
        self.closest.append(float("inf"))
        self.first_stops.append(None)
        self.history.append([])

    def prob(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> float:
        p = self.policy.prob(pixels, state, stage)
        if (self.alpha is not None and stage == 1 and self.first_stops
                and self.first_stops[-1] is None and float(p) > self.alpha
                and state.get("predicates") is not None):
            done = bool(torch.as_tensor(state["predicates"]).reshape(-1)[0] > 0.5)
            held = bool(torch.as_tensor(state["cup_grasped"]).reshape(-1)[0] > 0.5)
            self.first_stops[-1] = "done" if done else ("held" if held else "free")
        return p

    def act(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> torch.Tensor:
        from avid_rl.sim.props import CUP_GRASP_HEIGHT

        tcp = torch.as_tensor(state["ee_pos"]).reshape(-1)[:3]
        cup = torch.as_tensor(state["cup_pos"]).reshape(-1)[:3]
        if stage == 1 and self.closest:
            grasp = cup + torch.tensor([0.0, 0.0, CUP_GRASP_HEIGHT])
            self.closest[-1] = min(self.closest[-1], float((tcp - grasp).norm()))
        if self.history:
            self.history[-1].append((
                tcp.double().numpy().copy(), cup.double().numpy().copy(),
                float(torch.as_tensor(state["cup_upright"]).reshape(-1)[0]),
                bool(torch.as_tensor(state["cup_grasped"]).reshape(-1)[0] > 0.5),
                float(torch.as_tensor(state["grip"]).reshape(-1)[0]) if "grip" in state
                else float("nan")))
        return self.policy.act(pixels, state, stage)

    def knock_causes(self, knocked: list[bool]) -> list[dict[str, Any] | None]:
        """Per trial (``knocked``: the trial ended with the cup unrecoverable), what the
        fingers did in the step in which the cup's tilt passed 15 deg (None if not knocked):
        "dropped" if the cup was in the pads in the 3 steps before, else the tcp's move in
        that step (the one before it if the trial ended there), "down" / "up" (mostly
        vertical, over 0.5 cm) or "sideways"; with the tcp's height over the cup's grasp
        point and its offset from the cup's axis along the fingers' travel (x) and across
        the pads (y) as the step began. A drop also records ``released``: whether the
        fingers opened (their closure fell by more than RELEASE_CLOSURE) between the last
        held step and the fall, i.e. the policy let go, rather than the cup slipping out of
        a grip that stayed shut."""
        from avid_rl.sim.props import CUP_GRASP_HEIGHT
        from avid_rl.sim.tasks import UPRIGHT_COS

        causes: list[dict[str, Any] | None] = []
        for hist, hit in zip(self.history, knocked, strict=True):
            if not hit or not hist:
                causes.append(None)
                continue
            tilted = [i for i, h in enumerate(hist) if h[2] < UPRIGHT_COS]
            j = max(0, (tilted[0] if tilted else len(hist)) - 1)  # the last upright state
            tcp, cup = hist[j][0], hist[j][1]
            after = hist[j + 1][0] if j + 1 < len(hist) else None
            move = (after - tcp if after is not None
                    else tcp - hist[j - 1][0] if j > 0 else np.zeros(3))
            released = None
            held = [i for i in range(max(0, j - 3), j + 1) if hist[i][3]]
            if held:
                cause = "dropped"
                closure = [h[4] for h in hist[held[-1]:j + 2]]
                if not np.isnan(closure).any():
                    released = bool(closure[0] - min(closure) > RELEASE_CLOSURE)
            elif abs(move[2]) > 0.005 and abs(move[2]) >= np.hypot(move[0], move[1]):
                cause = "down" if move[2] < 0 else "up"
            else:
                cause = "sideways"
            causes.append({"cause": cause, "step": j,
                           "tcp_over_grasp_m": float(tcp[2] - cup[2] - CUP_GRASP_HEIGHT),
                           "tcp_from_axis_m": float(np.hypot(*(tcp[:2] - cup[:2]))),
                           "tcp_from_axis_xy_m": [float(v) for v in tcp[:2] - cup[:2]],
                           "released": released})
        return causes

    def summary(self) -> str:
        if not self.closest:
            return "no trial"
        near = sum(d <= 0.02 for d in self.closest)
        text = (f"the tcp's closest to the cup's grasp point in a trial (stage 1): median "
                f"{np.median(self.closest):.3f} m, within 2 cm in {near} of "
                f"{len(self.closest)}")
        if self.alpha is not None:
            n = {k: self.first_stops.count(k) for k in ("done", "held", "free")}
            text += (f"; C_1 first passes α in {sum(n.values())} of {len(self.first_stops)} "
                     f"trials: stage 1 done {n['done']}, the cup in the pads but not yet "
                     f"lifted {n['held']}, not held {n['free']}")
        return text


def knock_text(knocks: list[dict[str, Any] | None]) -> str:
    """The knocked-over trials by what the fingers did as the cup began to fall."""
    hits = [k for k in knocks if k is not None]
    if not hits:
        return "no cup knocked over"
    parts = []
    for cause in ("dropped", "down", "sideways", "up"):
        group = [k for k in hits if k["cause"] == cause]
        if group:
            over = np.median([k["tcp_over_grasp_m"] for k in group]) * 100
            axis = np.median([k["tcp_from_axis_m"] for k in group]) * 100
            ax, ay = np.median(np.abs([k["tcp_from_axis_xy_m"] for k in group]), axis=0) * 100
            let_go = sum(bool(k.get("released")) for k in group)
            opened = f", the fingers opened in {let_go}" if cause == "dropped" else ""
            parts.append(f"{cause} {len(group)} (tcp {over:+.1f} cm over the grasp point, "
                         f"{axis:.1f} cm from the axis: |x| {ax:.1f}, |y| {ay:.1f}{opened})")
    return (f"knocked over in {len(hits)} of {len(knocks)} trials, as the cup began to "
            f"fall: {', '.join(parts)}")


def _robot_frames(data: dict[str, Any]) -> list[Any]:
    from avid_rl.data.storage import FrameDataset

    return [FrameDataset.load(data[name]["path"]).frames.to_tensordict()
            for name in ROBOT_DATASETS]


def split_by_episode(frames: Any, every: int = HELD_OUT_EVERY) -> tuple[Any, Any]:
    """(train, held out): every ``every``-th episode held out whole, never single frames."""
    held = (frames.get(keys.EPISODE) % every) == every - 1
    return frames[~held], frames[held]


def privileged_splits(cfg: DictConfig, data: dict[str, Any]) -> tuple[Any, list[Any]]:
    """(train frames, [held-out frames per robot dataset]) for the privileged classifiers:
    the random data and the scripted robot demos split by episode, the demos' frames
    carrying their soft approach labels (``APPROACH``) where
    ``classifier.train.approach_positives`` asks for them, and only the datasets
    ``diagnose.privileged_positives`` names giving positives (``POSITIVE_OK``)."""
    random_frames, demos = _robot_frames(data)
    train_cfg = cfg.classifier.train
    num_stages = int(cfg.task.num_stages)
    sources = list(cfg.diagnose.get("privileged_positives", ROBOT_DATASETS))
    window = int(train_cfg.get("approach_positives", 0)) if "robot_demos" in sources else 0
    demos.set(APPROACH, approach_labels(
        demos, num_stages, window, float(train_cfg.get("approach_decay", 1.0)),
        float(train_cfg.get("approach_scale", 1.0))))
    random_frames.set(APPROACH, torch.zeros(random_frames.shape[0], num_stages + 1))
    for name, frames in zip(ROBOT_DATASETS, (random_frames, demos), strict=True):
        frames.set(POSITIVE_OK, torch.full((frames.shape[0],), name in sources))
    splits = [split_by_episode(f) for f in (random_frames, demos)]
    return torch.cat([t for t, _ in splits]), [h for _, h in splits if h.shape[0]]


def precision_recall_table(prob_fn: Callable[[torch.Tensor, int], torch.Tensor],
                           latents: torch.Tensor, labels: torch.Tensor,
                           threshold: float) -> list[dict[str, float]]:
    """Precision / recall of C_1..C_S at ``threshold`` against the simulator's labels."""
    rows = []
    for s in range(1, labels.shape[1]):
        with torch.no_grad():
            pred = prob_fn(latents, s) > threshold
        truth = labels[:, s]
        tp, fp = int((pred & truth).sum()), int((pred & ~truth).sum())
        fn = int((~pred & truth).sum())
        rows.append({"stage": s, "positives": int(truth.sum()), "predicted": int(pred.sum()),
                     "precision": tp / (tp + fp) if tp + fp else float("nan"),
                     "recall": tp / (tp + fn) if tp + fn else float("nan")})
    return rows


def _pr_text(rows: list[dict[str, float]]) -> str:
    def f(x: float) -> str:
        return "–" if math.isnan(x) else f"{x:.2f}"

    return "; ".join(f"C{r['stage']} P {f(r['precision'])} R {f(r['recall'])} "
                     f"(n+={r['positives']})" for r in rows)


# ------------------------------------------------------------------------------- rungs
class SimPlanningPolicy:
    """Rung 1's :class:`~avid_rl.learning.evaluate.StagePolicy`: SimCEM + the predicates."""

    def __init__(self, env: Any, planner: Any) -> None:
        self.env, self.planner = env, planner
        self.plan_s: list[float] = []

    def reset(self) -> None:
        self.planner.reset()

    def reseed(self, seed: int) -> None:
        self.planner.reseed(seed)

    def prob(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> float:
        from avid_rl.diagnostics.sim_cem import predicate_prob

        return predicate_prob(self.env.env, stage)

    def act(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> torch.Tensor:
        t0 = time.perf_counter()
        action = self.planner.act(self.env.env, stage)
        self.plan_s.append(time.perf_counter() - t0)
        return action


def rung_sim_planning(cfg: DictConfig, out: Path) -> tuple[EvalResult, dict[str, Any]]:
    from avid_rl.diagnostics.sim_cem import SimCEM

    p = cfg.planner
    planner = SimCEM(horizon=int(p.horizon), num_candidates=int(p.num_candidates),
                     num_elites=int(p.num_elites), iterations=int(p.iterations),
                     init_std=float(p.get("init_std", 1.0)),
                     min_std=float(p.get("min_std", 0.05)),
                     warm_start=bool(p.get("warm_start", True)),
                     reward_on=str(p.get("reward_on", "all")),
                     action_repeat=int(p.get("action_repeat", 1)), seed=int(cfg.seed))
    env = _eval_env(cfg, str(cfg.diagnose.get("start", "default")))
    policy = SimPlanningPolicy(env, planner)
    try:
        result = evaluate_policy(env, policy, _ladder_algorithm(cfg), out,
                                 task=cfg.task.name, desc="ladder: sim planning")
    finally:
        planner.close()
    plan_s = float(np.mean(policy.plan_s)) if policy.plan_s else float("nan")
    return result, {"plan_s": plan_s, "plans": len(policy.plan_s),
                    "text": f"CEM in the true physics, {len(policy.plan_s)} plans at "
                            f"{plan_s:.3f} s each"}


def world_model_error(model: torch.nn.Module, data: dict[str, Any], horizon: int
                      ) -> dict[str, float]:
    """Open-loop latent prediction error relative to the latent variance at k = 1, 3, H.

    On the episodes of the random robot data the world model did not train on
    (:func:`avid_rl.runs.phases.world_model_split`), not the privileged classifiers' split.
    """
    from avid_rl.data.storage import FrameDataset
    from avid_rl.runs.phases import world_model_split
    from avid_rl.world_model.evaluate import evaluate_world_model

    _, held = world_model_split(FrameDataset.load(data["robot_random"]["path"]))
    k = min(int(horizon), int(held.frames.get(keys.STEP).max()))
    ev = evaluate_world_model(model, held, k=k)
    out = {"latent_variance": ev["latent_variance"], "k": k}
    for j in sorted({1, min(3, k), k}):
        out[f"rel_err_{j}"] = ev[f"pred_latent_rel_{j}"]
    return out


IMAGINED_CAP = 4000  # imagined latents per stage and label (as the encoded negatives)


@torch.no_grad()
def imagined_latents(world_model: torch.nn.Module, frames: Any, encode: Callable, k: int,
                     generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor,
                                                          torch.Tensor]:
    """What a planner scores: from every frame of ``frames``' episodes, the world model's
    open-loop rollout of the recorded actions for 1..``k`` steps. Returns the imagined
    latents ``[M, D]``, the simulator's stage labels ``[M, S+1]`` of the real frames they
    predict and whether those may be positives (``POSITIVE_OK``), at most
    :data:`IMAGINED_CAP` per look-ahead drawn at random."""
    z = torch.cat([encode(p) for p in frames.get(keys.PIXELS).split(256)])
    actions = frames.get(keys.ACTION).to(z)
    step = frames.get(keys.STEP).reshape(-1)
    episode = frames.get(keys.EPISODE).reshape(-1)
    labels = stage_labels(frames)
    ok = (frames.get(POSITIVE_OK) if POSITIVE_OK in frames.keys()
          else torch.ones(len(step), dtype=torch.bool))
    n = len(step)
    out_z, out_lab, out_ok = [], [], []
    imagined = z.clone()
    for j in range(1, int(k) + 1):
        src = torch.arange(n - j)  # frame i predicts frame i + j: consecutive, one episode
        valid = (step[src + j] == step[src] + j) & (episode[src + j] == episode[src])
        imagined = world_model.transition(imagined[:n - j], actions[src + j - 1])
        keep = valid.nonzero().squeeze(-1)
        if len(keep) > IMAGINED_CAP:
            keep = keep[torch.randperm(len(keep), generator=generator)[:IMAGINED_CAP]]
        out_z.append(imagined[keep])
        out_lab.append(labels[keep + j])
        out_ok.append(ok[keep + j])
    return torch.cat(out_z), torch.cat(out_lab), torch.cat(out_ok)


def privileged_classifiers(cfg: DictConfig, frames: Any, encode: Callable,
                           world_model: torch.nn.Module | None = None,
                           mined: list[tuple[int, torch.Tensor, bool]] | None = None) -> Any:
    """C_0..C_S trained on the simulator's stage labels of robot frames (diagnostic only);
    with ``diagnose.imagined_labels = k`` also on the ``world_model``'s imagined latents
    (:func:`imagined_latents`), labelled by the real frames they predict; ``mined``: the
    planner's pass frames (stage, pixels, whether the stage held), as
    :func:`refine_stages` labels them."""
    from avid_rl.runs.components import build_classifiers

    clf = build_classifiers(cfg)
    clf.other_positives_as_negatives = False  # the labels say exactly what is negative
    labels = stage_labels(frames)
    soft = frames.get(APPROACH) if APPROACH in frames.keys() else torch.zeros(labels.shape)
    soft = torch.where(labels, torch.zeros_like(soft), soft)  # a done frame stays hard
    # a done frame of a dataset that gives no positives is no negative either: left out
    may_be_positive = (frames.get(POSITIVE_OK) if POSITIVE_OK in frames.keys()
                       else torch.ones(labels.shape[0], dtype=torch.bool))
    pixels = frames.get(keys.PIXELS)
    g = torch.Generator().manual_seed(int(cfg.seed))
    for s in range(labels.shape[1]):
        approach = soft[:, s] > 0
        pos = (labels[:, s] & may_be_positive).nonzero().squeeze(-1)
        neg = (~labels[:, s] & ~approach).nonzero().squeeze(-1)
        if len(neg) > 4000:  # plenty of negatives: keep memory flat
            neg = neg[torch.randperm(len(neg), generator=g)[:4000]]
        if len(pos):
            clf.add_positives(s, pixels[pos])
        if bool(approach.any()):
            clf.add_positives(s, pixels[approach], soft[approach, s])
        if len(neg):
            clf.add_negatives(s, pixels[neg])
    for stage, px, held in mined or []:
        if held:
            clf.add_positives(stage, px.unsqueeze(0))
        else:
            clf.add_negatives(stage, px.unsqueeze(0))
    extra = None
    k = int(cfg.diagnose.get("imagined_labels", 0) or 0)
    if k:
        if world_model is None:
            raise ValueError("diagnose.imagined_labels needs the world model to imagine with")
        z, lab, ok = imagined_latents(world_model, frames, encode, k, g)

        def capped(part: torch.Tensor) -> torch.Tensor:
            if len(part) <= IMAGINED_CAP:
                return part
            return part[torch.randperm(len(part), generator=g)[:IMAGINED_CAP]]

        extra = {s: (capped(z[lab[:, s] & ok]), capped(z[~lab[:, s]]))
                 for s in range(lab.shape[1])}
    clf.fit(encode=encode, steps=int(cfg.classifier.train.steps), extra_latents=extra)
    return clf


def _world_model(cfg: DictConfig) -> tuple[dict[str, Any], Any]:
    from avid_rl.runs.phases import collect_phase, human_demos_of, world_model_phase
    from avid_rl.world_model.train import load_world_model

    _, data = collect_phase(cfg)
    data = human_demos_of(cfg, data)
    return data, load_world_model(world_model_phase(cfg, data)["model"])


def privileged_inputs(cfg: DictConfig, scratch: Path) -> tuple[dict[str, Any], Any, Any,
                                                                  Any, Any]:
    """What rung 2 and its benchmarks start from: (the datasets, the cached world model,
    its :class:`~avid_rl.runs.components.LatentModel` (``scratch`` for its files), the
    privileged classifiers' train frames, their held-out frames of all robot datasets)."""
    from avid_rl.runs.components import LatentModel, to_plain

    data, world_model = _world_model(cfg)
    model = LatentModel(world_model, to_plain(cfg.world_model.train), scratch)
    train, held = privileged_splits(cfg, data)
    return data, world_model, model, train, torch.cat(held)


REFINE_SEED = 80000  # refinement round r plays seeds 80000 + 1000 r + trial: never evaluated


def refine_waypoints(cfg: DictConfig, env: Any, policy: WaypointStagePolicy, train: Any,
                     encode: Callable, extra: Any, rounds: int, trials: int,
                     wrap: Callable[[Any], Any] = lambda c: c) -> list[dict[str, int]]:
    """Algorithm 1's online refinement, for the waypoints, with the simulator as the
    oracle (rung 2 only): each round plays ``trials`` rung-2 trials on seeds of its own;
    the frame at every pass of a waypoint's classifier is labelled by the waypoint's
    predicate (a confirmed pass: a positive; a false one: a negative), all mined frames
    so far join the classifier's data (with ``extra``) and each classifier is refit
    (``wrap``ped, e.g. by the guard). Returns per round the passes and the true ones."""
    from tensordict import TensorDict

    from avid_rl.learning.evaluate import run_policy_trial

    algo = _ladder_algorithm(cfg)
    mined: list[Any] = []
    history = []
    for r in range(rounds):
        policy.pass_frames = []
        truly_before = sum(policy.counts["passed_truly"].values())
        for t in tqdm(range(trials), desc=f"ladder: refine the waypoints, round {r + 1}",
                      leave=False):
            run_policy_trial(env, policy, algo, REFINE_SEED + 1000 * r + t, trial=t)
        passes, policy.pass_frames = policy.pass_frames, None
        history.append({"round": r + 1, "passes": len(passes),
                        "truly": sum(policy.counts["passed_truly"].values()) - truly_before})
        if passes:
            n = len(passes)
            # the placed frames (cup waypoints only) carry PLACED_STATE: the same keys
            kept = WAYPOINT_STATE if extra is None else PLACED_STATE
            mined.append(TensorDict({
                keys.PIXELS: torch.stack([px for px, _ in passes]),
                keys.STATE: TensorDict({k: torch.stack([st[k] for _, st in passes])
                                        for k in kept}, [n])}, [n]))
        if not mined:
            continue
        data = torch.cat(mined if extra is None else [extra, *mined])
        for name in policy.waypoints:
            policy.waypoints[name] = wrap(waypoint_classifier(cfg, train, name, encode, data))
    policy.counts = {"segments": 0, "passed": dict.fromkeys(policy.waypoints, 0),
                     "passed_truly": dict.fromkeys(policy.waypoints, 0)}
    return history


STAGE_REFINE_SEED = 90000  # stage refinement round r plays 90000 + 1000 r + trial


class PassRecorder:
    """A rung-2 policy, unchanged, that keeps a copy of every frame where its C_stage
    passes α, with whether the stage truly holds there (the simulator's predicate): the
    frames Algorithm 1 would ask the person about, answered by the simulator."""

    def __init__(self, policy: Any, alpha: float) -> None:
        self.policy, self.alpha = policy, float(alpha)
        self.passes: list[tuple[int, torch.Tensor, bool]] = []

    def reset(self) -> None:
        self.policy.reset()

    def reseed(self, seed: int) -> None:
        self.policy.reseed(seed)

    def prob(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> float:
        p = float(self.policy.prob(pixels, state, stage))
        if p > self.alpha and int(stage) >= 1:
            held = bool(torch.as_tensor(state["predicates"]).reshape(-1)[int(stage) - 1])
            self.passes.append((int(stage), torch.as_tensor(pixels).clone(), held))
        return p

    def act(self, pixels: torch.Tensor, state: dict[str, Any], stage: int) -> torch.Tensor:
        return self.policy.act(pixels, state, stage)


def refine_stages(cfg: DictConfig, env: Any, policy: Any, rebuild: Callable[[list], Any],
                  rounds: int, trials: int) -> list[dict[str, int]]:
    """Algorithm 1's online refinement for rung 2's stage classifiers, the simulator as the
    oracle: each round plays ``trials`` trials on seeds of its own; every frame where a
    C_stage passes α is labelled by the stage's predicate (a positive where it holds, a
    negative where not), and ``rebuild(all mined so far)`` refits the classifiers, which
    the policy then plans and stops with. Returns per round the passes and the true ones."""
    from avid_rl.learning.evaluate import run_policy_trial

    algo = _ladder_algorithm(cfg)
    mined: list[tuple[int, torch.Tensor, bool]] = []
    history = []
    for r in range(rounds):
        recorder = PassRecorder(policy, float(cfg.algorithm.alpha))
        for t in tqdm(range(trials), desc=f"ladder: refine the stages, round {r + 1}",
                      leave=False):
            run_policy_trial(env, recorder, algo, STAGE_REFINE_SEED + 1000 * r + t, trial=t)
        passes = Counter(stage for stage, _, _ in recorder.passes)
        truly = Counter(stage for stage, _, held in recorder.passes if held)
        history.append({"round": r + 1, "passes": len(recorder.passes),
                        "truly": sum(truly.values()),
                        "by_stage": {s: [passes[s], truly[s]] for s in sorted(passes)}})
        mined += recorder.passes
        policy.classifiers = rebuild(mined)
    return history


def rung_privileged_reward(cfg: DictConfig, out: Path) -> tuple[EvalResult, dict[str, Any]]:
    from avid_rl.runs.components import build_planner

    data, world_model, model, train, held_all = privileged_inputs(cfg, out / "unused")
    clf = privileged_classifiers(cfg, train, model.encode, world_model)
    held_latents = torch.cat([model.encode(p) for p in held_all.get(keys.PIXELS).split(256)])
    alpha = float(cfg.algorithm.alpha)
    wm_err = world_model_error(world_model, data, int(cfg.planner.horizon))
    env = _eval_env(cfg, str(cfg.diagnose.get("start", "default")))
    planner = build_planner(cfg, world_model)
    waypoints = waypoint_names(cfg.diagnose.get("waypoint"))
    explain: dict[str, Any] = {}
    guard_weight = cfg.diagnose.get("guard")
    guard = None
    if guard_weight is not None:
        guard = guard_classifier(cfg, train, model.encode)
        up = cup_up_labels(held_all)
        with torch.no_grad():
            fallen_read = guard.prob(held_latents, 1).reshape(-1) < 0.5

        def share(m: torch.Tensor) -> float | None:  # of the held-out frames in ``m``
            return float(fallen_read[m].float().mean()) if bool(m.any()) else None

        explain["guard"] = {"weight": float(guard_weight), "fallen_frames": int((~up).sum()),
                            "fallen_caught": share(~up), "false_alarms": share(up)}
        clf_plan = Guarded(clf, guard, float(guard_weight))
    else:
        clf_plan = clf
    if not waypoints:
        policy = LatentStagePolicy(model, clf_plan, planner, env.action_dim)
    else:
        n_placed = int(cfg.diagnose.get("waypoint_frames", 0) or 0)
        placed = None
        if n_placed:
            from avid_rl.diagnostics.placed import SEED_OFFSET, near_cup_frames

            placed = near_cup_frames(cfg, n_placed, int(cfg.seed) + SEED_OFFSET, waypoints)
        classifiers, held_pr = {}, {}
        radius = waypoint_radius(cfg)
        for name in waypoints:
            classifiers[name] = waypoint_classifier(cfg, train, name, model.encode, placed)
            at = waypoint_labels(held_all, name, radius)
            held_pr[name] = precision_recall_table(classifiers[name].prob, held_latents,
                                                   torch.stack([~at, at], -1), alpha)[0]
        weight = cfg.diagnose.get("waypoint_weight")
        wp_alpha = cfg.diagnose.get("waypoint_alpha")
        wp_alpha = alpha if wp_alpha is None else float(wp_alpha)
        if guard is not None:
            classifiers = {name: Guarded(c, guard, float(guard_weight))
                           for name, c in classifiers.items()}
        policy = WaypointStagePolicy(model, clf_plan, planner, env.action_dim, classifiers,
                                     WAYPOINTS[waypoints[0]]["stage"], wp_alpha,
                                     None if weight is None else float(weight), radius)
        rounds = int(cfg.diagnose.get("waypoint_refine", 0) or 0)
        refined = []
        if rounds:
            refined = refine_waypoints(
                cfg, env, policy, train, model.encode, placed, rounds,
                int(cfg.diagnose.get("waypoint_refine_trials", 10)),
                (lambda c: Guarded(c, guard, float(guard_weight))) if guard is not None
                else (lambda c: c))
            for name in waypoints:  # the refined classifiers on the same held-out frames
                c = policy.waypoints[name]
                c = c.classifiers if isinstance(c, Guarded) else c
                at = waypoint_labels(held_all, name, radius)
                held_pr[name] = precision_recall_table(c.prob, held_latents,
                                                       torch.stack([~at, at], -1), alpha)[0]
        explain["waypoint"] = {"names": waypoints, "held_out_pr": held_pr,
                               "placed_frames": n_placed, "counts": policy.counts,
                               "refined": refined}
    stage_rounds = int(cfg.diagnose.get("refine", 0) or 0)
    explain["refine"] = (refine_stages(
        cfg, env, policy, lambda mined: privileged_classifiers(
            cfg, train, model.encode, world_model, mined),
        stage_rounds, int(cfg.diagnose.get("refine_trials", 10))) if stage_rounds else [])
    if stage_rounds:  # the held-out figures are those of the classifiers evaluated
        clf = policy.classifiers
    pr = precision_recall_table(clf.prob, held_latents, stage_labels(held_all), alpha)
    # what the planner scores: the same held-out episodes' imagined latents, 1..L steps on
    look_ahead = int(cfg.planner.horizon) * int(cfg.planner.get("action_repeat", 1) or 1)
    z_imagined, labels_imagined, _ = imagined_latents(
        world_model, held_all, model.encode, look_ahead, torch.Generator().manual_seed(
            int(cfg.seed)))
    pr_imagined = precision_recall_table(clf.prob, z_imagined, labels_imagined, alpha)
    tracked = ClosestToCup(policy, alpha) if cfg.task.name in CUP_FIRST_TASKS else None
    result = evaluate_policy(env, tracked or policy, _ladder_algorithm(cfg), out,
                             task=cfg.task.name, desc="ladder: privileged reward")
    errs = ", ".join(f"k={k.split('_')[-1]} {v:.2f}" for k, v in wm_err.items()
                     if k.startswith("rel_err"))
    imagined_k = int(cfg.diagnose.get("imagined_labels", 0) or 0)
    trained = (f" (trained also on their {imagined_k}-step imagined latents)" if imagined_k
               else "")
    text = (f"open-loop latent error / latent variance: {errs}; held-out episodes at "
            f"α={alpha}{trained}: {_pr_text(pr)}; on the same episodes' imagined latents, 1-"
            f"{look_ahead} steps ahead of each frame (what the planner scores): "
            f"{_pr_text(pr_imagined)}")
    if waypoints:
        c = policy.counts
        how = ("in legs" if policy.weight is None
               else f"reward log(C_{policy.stage} + {policy.weight:g} C_waypoint)")
        legs = "; ".join(
            f"{name} (held-out P at α {pr['precision']:.2f} R {pr['recall']:.2f}, "
            f"n+={pr['positives']}): passed by its classifier in {c['passed'][name]} of "
            f"{c['segments']} segments, truly there in {c['passed_truly'][name]}"
            for name, pr in explain["waypoint"]["held_out_pr"].items())
        extra = (f", with {explain['waypoint']['placed_frames']} frames placed near the cup"
                 if explain["waypoint"]["placed_frames"] else "")
        if explain["waypoint"]["refined"]:
            extra += ", refined on the planner's passes (" + ", ".join(
                f"round {h['round']}: {h['truly']} of {h['passes']} true"
                for h in explain["waypoint"]["refined"]) + ")"
        text += (f"; waypoints {' -> '.join(waypoints)} before stage {policy.stage}, {how}"
                 f"{extra}, passed at C_waypoint > {policy.alpha:g}: {legs}")
    if explain["refine"]:
        text += "; stage classifiers refined on the planner's passes, the simulator as the " \
                "oracle (" + ", ".join(
                    f"round {h['round']}: " + (" ".join(
                        f"C{s} {t} of {n} true" for s, (n, t) in h["by_stage"].items())
                        or "no passes")
                    for h in explain["refine"]) + ")"
    if guard is not None:
        g = explain["guard"]
        caught, alarms = (("–" if v is None else f"{v:.0%}")
                          for v in (g["fallen_caught"], g["false_alarms"]))
        text += (f"; planning rewards + {g['weight']:g} log C_up (the cup not fallen over; "
                 f"held out, C_up < 0.5 on {caught} of {g['fallen_frames']} fallen frames "
                 f"and {alarms} of the others)")
    if tracked is not None:
        knocks = tracked.knock_causes([t.unrecoverable for t in result.trials])
        text += f"; {tracked.summary()}; {knock_text(knocks)}"
        explain["closest_to_cup_m"] = tracked.closest
        explain["first_stops"] = tracked.first_stops
        explain["knocks"] = knocks
    return result, {"world_model": wm_err, "held_out_pr": pr,
                    "held_out_imagined_pr": pr_imagined, "imagined_labels": imagined_k,
                    **explain, "text": text}



def _attempt_stats(path: Path, alpha: float) -> dict[str, Any]:
    if not path.is_file():
        return {"attempts": 0}
    recs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    highest = [r.get("max_prob", r.get("prob")) for r in recs]
    highest = [h for h in highest if h is not None and not math.isnan(h)]
    outcomes: dict[str, int] = {}
    for r in recs:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    return {"attempts": len(recs), "outcomes": outcomes,
            "max_prob_median": float(np.median(highest)) if highest else float("nan"),
            "max_prob_above_alpha": (sum(h > alpha for h in highest) / len(highest)
                                     if highest else float("nan"))}


def _rung_cfg(cfg: DictConfig, out: Path, translator: str | None) -> DictConfig:
    """The main job's config for a rung: its own run folder, the ladder's trials."""
    from avid_rl import config_dir

    rung = cfg.copy()
    with open_dict(rung):
        rung.run_dir = str(out)
        rung.job = "main"
        rung.algorithm.eval.trials = int(cfg.diagnose.trials)
        rung.algorithm.eval.videos = int(cfg.diagnose.videos)
        if translator is not None and rung.translator.name != translator:
            rung.translator = OmegaConf.load(Path(config_dir()) / "translator" /
                                             f"{translator}.yaml")
    return rung


def _avid_explanation(cfg: DictConfig, run_dir: Path, result: EvalResult) -> dict[str, Any]:
    """Classifier P/R on held-out real robot frames, highest score per attempt, key presses."""
    from avid_rl.learning.stagewise import load_trained
    from avid_rl.runs.components import LatentModel, build_classifiers, to_plain

    data, world_model = _world_model(cfg)
    model = LatentModel(world_model, to_plain(cfg.world_model.train), run_dir / "unused")
    classifiers = build_classifiers(cfg)
    load_trained(run_dir / "train", model, classifiers)
    held = torch.cat([split_by_episode(f)[1] for f in _robot_frames(data)])
    latents = torch.cat([model.encode(p) for p in held.get(keys.PIXELS).split(256)])
    alpha = float(cfg.algorithm.alpha)
    pr = precision_recall_table(classifiers.prob, latents, stage_labels(held), alpha)
    attempts = _attempt_stats(run_dir / "train" / "attempts.jsonl", alpha)
    t = result.training
    presses = {"success": int(t.get("queries_success", 0)),
               "failure": int(t.get("queries_failure", 0))}
    text = (f"held-out robot frames at α={alpha}: {_pr_text(pr)}; {attempts['attempts']} "
            f"attempts, highest C per attempt median {attempts.get('max_prob_median', 0):.2f}, "
            f"above α in {attempts.get('max_prob_above_alpha', 0):.0%}; key presses "
            f"{presses['success']} yes / {presses['failure']} no; "
            f"{int(t.get('retrains', 0))} retrainings")
    return {"held_out_pr": pr, "attempts": attempts, "key_presses": presses,
            "retrains": int(t.get("retrains", 0)), "text": text}


def rung_avid(cfg: DictConfig, out: Path, run_avid: MainJob, translator: str | None = None,
              from_run: Path | None = None) -> tuple[EvalResult, dict[str, Any]]:
    """Rungs 3 and 4: AVID's main job ``run_avid`` on the rung's config (or the evaluation
    of ``from_run``'s trained AVID)."""
    rung = _rung_cfg(cfg, out, translator)
    if from_run is None:
        run_avid(rung)
        run_dir = out
    else:
        run_dir = from_run
    from avid_rl.learning.evaluate import evaluate_checkpoint
    from avid_rl.runs.components import LatentModel, build_classifiers, build_planner, to_plain

    if from_run is not None:  # evaluate the reused run under the ladder's trials
        _, world_model = _world_model(rung)
        model = LatentModel(world_model, to_plain(rung.world_model.train), out / "unused")
        result = evaluate_checkpoint(from_run / "train", _eval_env(rung), model,
                                     build_classifiers(rung), build_planner(rung, world_model),
                                     _ladder_algorithm(rung), out / "eval", task=cfg.task.name)
    else:
        result = _load_eval(out / "eval")
    return result, _avid_explanation(rung, run_dir, result)


def _load_eval(folder: Path) -> EvalResult:
    """The EvalResult the main job wrote to ``eval.json``."""
    from avid_rl.learning.evaluate import TrialResult

    js = json.loads((folder / "eval.json").read_text())
    trials = [TrialResult(**t) for t in js["trials"]]
    return EvalResult(num_stages=js["num_stages"], trials=trials, successes=js["successes"],
                      rates=js["rates"], intervals=[tuple(iv) for iv in js["intervals"]],
                      wall_s=js["wall_s"], training=js.get("training", {}),
                      files=js.get("files", {}))


# ------------------------------------------------------------------------------ writers
def write_ladder(rows: list[dict[str, Any]], out: Path, task: str) -> dict[str, Path]:
    """``ladder.md`` (table + explanations), ``ladder.csv``, ``ladder.json``, ``ladder.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(rows, key=lambda r: RUNGS.index(r["rung"]))  # table order = ladder order
    S = max(len(r["rates"]) for r in rows)
    paths = {name: out / f"ladder.{name}" for name in ("md", "csv", "json", "png")}
    with paths["csv"].open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["rung", "stage", "successes", "trials", "rate", "wilson_lo", "wilson_hi",
                    "wall_s"])
        for r in rows:
            for s in range(len(r["rates"])):
                lo, hi = r["intervals"][s]
                w.writerow([r["rung"], s + 1, r["successes"][s], r["trials"],
                            f"{r['rates'][s]:.4f}", f"{lo:.4f}", f"{hi:.4f}",
                            f"{r['wall_s']:.1f}"])
    head = "| rung | " + " | ".join(f"stage {s}" for s in range(1, S + 1)) + " | wall |"
    lines = [f"# Diagnostic ladder: {task}", "",
             "Per-stage cumulative success (95 % Wilson interval) under AVID's evaluation "
             f"protocol, {rows[0]['trials']} trials on the same seeds for every rung.", "",
             head, "|---|" + "---|" * S + "---|"]
    for r in rows:
        cells = [f"{100 * r['rates'][s]:.0f}% [{100 * lo:.0f}, {100 * hi:.0f}]"
                 for s, (lo, hi) in enumerate(r["intervals"])]
        lines.append(f"| {TITLES[r['rung']]} | " + " | ".join(cells) +
                     f" | {r['wall_s'] / 60:.1f} min |")
    lines += ["", "What explains each rung:", ""]
    lines += [f"- **{TITLES[r['rung']]}**: {r['explain']['text']}" for r in rows]
    lines += ["", drop_verdict(rows), ""]
    paths["md"].write_text("\n".join(lines))
    paths["json"].write_text(json.dumps(rows, indent=2, default=str))

    fig, ax = plt.subplots(figsize=(2.6 + 1.4 * S, 4.0))
    width = 0.8 / len(rows)
    for i, r in enumerate(rows):
        x = np.arange(len(r["rates"])) + (i - (len(rows) - 1) / 2) * width
        rates = np.array(r["rates"])
        err = np.array([[rate - lo, hi - rate] for rate, (lo, hi) in
                        zip(rates, r["intervals"], strict=True)]).T
        ax.bar(x, np.maximum(rates, 0.01), width, yerr=err, capsize=2,
               label=TITLES[r["rung"]])
    ax.set_xticks(np.arange(S), [f"stage {s}" for s in range(1, S + 1)])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success up to stage")
    ax.set_title(f"diagnostic ladder: {task} ({rows[0]['trials']} trials)")
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    fig.tight_layout()
    fig.savefig(paths["png"], dpi=130)
    plt.close(fig)
    return paths


def drop_verdict(rows: list[dict[str, Any]]) -> str:
    """One sentence: the first rung whose stage-1 success falls well below the one above."""
    for upper, lower in zip(rows, rows[1:], strict=False):
        if lower["rates"][0] + 0.2 <= upper["rates"][0]:
            return (f"Success drops between rung '{upper['rung']}' "
                    f"({upper['rates'][0]:.0%} at stage 1) and '{lower['rung']}' "
                    f"({lower['rates'][0]:.0%}): the component that rung adds fails.")
    if rows[0]["rates"][0] < 0.5:
        first = rows[0]["rung"]
        if first == RUNGS[0]:
            return (f"Already the top rung '{first}' fails at stage 1 "
                    f"({rows[0]['rates'][0]:.0%}): the planner settings or the task itself.")
        above = ",".join(RUNGS[:RUNGS.index(first) + 1])
        return (f"The first rung run, '{first}', fails at stage 1 ({rows[0]['rates'][0]:.0%}); "
                f"the rungs above it were not run, so this does not say which component "
                f"breaks (diagnose.rungs=[{above}]).")
    return "No rung drops by 20 points or more at stage 1."


# --------------------------------------------------------------------------------- job
def diagnose_job(cfg: DictConfig, out: Path, *, run_avid: MainJob) -> dict[str, Any]:
    """``avid-rl job=diagnose``: run the selected rungs into ``out``, write the ladder table
    and plot. ``run_avid`` is AVID's main job, run for the AVID rungs:
    :func:`avid_rl.jobs.diagnose_job` passes :func:`avid_rl.jobs.run_avid`, so the ladder
    never imports the jobs layer above it."""
    rungs, from_run = check_diagnose_config(cfg)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runners: dict[str, Callable[[Path], tuple[EvalResult, dict[str, Any]]]] = {
        "sim_planning": lambda o: rung_sim_planning(cfg, o),
        "privileged_reward": lambda o: rung_privileged_reward(cfg, o),
        "oracle_translation": lambda o: rung_avid(cfg, o, run_avid, translator="oracle"),
        "avid": lambda o: rung_avid(cfg, o, run_avid, from_run=from_run),
    }
    rows = []
    for name in rungs:
        t0 = time.monotonic()
        log.info("ladder: rung %s", name)
        result, explain = runners[name](out / name)
        rows.append({"rung": name, "trials": len(result.trials), "rates": result.rates,
                     "successes": result.successes,
                     "intervals": [list(iv) for iv in result.intervals],
                     "wall_s": time.monotonic() - t0, "explain": explain})
        log.info("ladder: %s per-stage success %s", name, [f"{r:.0%}" for r in result.rates])
        write_ladder(rows, out, cfg.task.name)  # after every rung: a kill loses little
    paths = write_ladder(rows, out, cfg.task.name)
    log.info("ladder: %s", paths["md"])
    return {"report": str(paths["md"]), "rows": rows,
            "success_rate": rows[-1]["rates"] if rows else []}
