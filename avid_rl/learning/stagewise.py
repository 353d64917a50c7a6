"""Algorithm 1 of AVID: stage-wise latent MPC with learned resets, feedback, EXPLORE, retraining.

:class:`StageWiseTrainer` runs the paper's forward pass (§IV-B), then the same procedure in
reverse back to the initial state, and repeats whole passes until the task is reliable or an
online budget is spent. It owns the online dataset, the goal images (and negatives) per stage,
the counters, the query log and the checkpoint, and it talks to the other components only
through the four small protocols below, so the real simulator, world model, classifiers and
planner (or the toy stand-ins in :mod:`avid_rl.testing.toy`) plug in unchanged.

One *attempt* (lines 6-19 of Algorithm 1): MPC-CEM towards the goal stage with
``log C_goal`` as reward for ``attempt_steps`` steps (stopping early once C_goal > α when
``stop_on_threshold``); if C_goal(last frame) > α ask the oracle: success adds the frame to
the stage's goal images and moves on; failure labels the frame a negative, runs EXPLORE
(random moves, several queries; answers become positives/negatives), retrains (per the
schedule) and, as the text says, switches to the reset behaviour; either way ``attempts``
goes back to 0 (line 16 as written). Below the threshold the planner resets with C_{goal∓1}.
After K consecutive misses the model and classifiers are retrained and attempts restart.
With ``query_peak_above`` an attempt that never passed α also asks about its highest-C_goal
frame (an option, off by default: the paper asks only above α); with
``advance_on_peak_yes`` a "yes" there asks about the current frame too, and a second "yes"
moves on as a success does.
The trainer checkpoints after every attempt; a killed run resumes from there exactly.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import random
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np
import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from avid_rl import keys
from avid_rl.data.storage import load_frames, save_frames
from avid_rl.files import CHECKPOINT, atomic_write_text, save_checkpoint
from avid_rl.learning.explore import explore_actions, query_schedule
from avid_rl.learning.oracles import FeedbackOracle

# ---------------------------------------------------------------------------------------------
# Protocols: what the trainer needs from the other components (adapt real ones to these)
# ---------------------------------------------------------------------------------------------

Observation = tuple[torch.Tensor, dict[str, torch.Tensor]]
"""``(pixels uint8 [H, W, 3], privileged state)``; the state holds ``predicates`` bool [S]
(stage i's predicate at index i-1), optionally ``unrecoverable`` (bool scalar: a person would
have to step in), and any further fixed-shape privileged entries. Learned components never
see the state; oracles and evaluation do."""


@runtime_checkable
class Env(Protocol):
    """The robot (simulated or real) as the stage machine sees it."""

    num_stages: int  # S
    action_dim: int  # A

    def reset(self, seed: int | None = None) -> Observation:
        """Put the scene in its initial state (in the lab: a person does); first observation."""

    def step(self, action: torch.Tensor, goal: int | None = None) -> Observation:
        """Execute one action float32 [A] in [-1, 1] taken towards stage ``goal``; the next
        observation. An env whose observations carry ``keys.LATENT`` (and ``keys.REWARD``,
        log C_goal of the new frame: the TorchRL transform chain) saves the stage machine
        its own encoding; any other env is encoded by the model."""

    def snapshot(self) -> dict[str, Any]:
        """Everything needed to put the scene back exactly (physics state, RNG) for resume,
        as tensors / JSON-able values. A real robot returns ``{}``: the world is its own state."""

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Undo to a :meth:`snapshot` (a real robot: no-op)."""


@runtime_checkable
class Model(Protocol):
    """The latent variable model: an encoder for classifiers/planner, trained online."""

    def encode(self, pixels: torch.Tensor) -> torch.Tensor:
        """uint8 [B, H, W, 3] -> latent float32 [B, D] (the encoder mean)."""

    def fit(self, frames: TensorDict, steps: int) -> None:
        """Train ``steps`` gradient steps on flat frames [N] (pixels, action, episode, step)."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> Any: ...


@runtime_checkable
class Classifiers(Protocol):
    """Stage success classifiers C_0..C_S on latents (C_0: the initial state).

    Their training sets are images, encoded by the current encoder at every :meth:`fit`:
    a latent kept across a world-model update would be stale."""

    def prob(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        """C_stage(latent [B, D]) in (0, 1), shape [B]."""

    def log_prob(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        """log C_stage(latent [B, D]), shape [B], without saturating far from the goal."""

    def add_positives(self, stage: int, images: torch.Tensor) -> None:
        """Add labelled successes, uint8 images [n, H, W, 3], for ``stage``."""

    def add_negatives(self, stage: int, images: torch.Tensor) -> None:
        """Add labelled failures, uint8 images [n, H, W, 3], for ``stage``."""

    def fit(self, encode: Callable[[torch.Tensor], torch.Tensor],
            negatives_pool: torch.Tensor, steps: int) -> Any:
        """Retrain all C_0..C_S on their images encoded by ``encode`` now;
        ``negatives_pool`` [M, H, W, 3] are robot frames used as negatives."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> Any: ...


@runtime_checkable
class Planner(Protocol):
    """MPC-CEM in latent space: one action per call, re-planned every step."""

    def reset(self) -> None:
        """Forget warm starts (called at the start of every MPC segment)."""

    def plan(self, latent: torch.Tensor,
             reward_fn: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """Best action float32 [A] to execute now from ``latent`` [1, D] under ``reward_fn``
        (latents [..., D] -> rewards [...], here ``log C_goal``)."""


# ---------------------------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------------------------


@dataclass
class RetrainConfig:
    """When and how long to retrain after a failure or after K misses."""

    model_steps: int = 200
    classifier_steps: int = 200
    every: int = 1  # retrain on every n-th trigger (1 = the paper: every time)
    pool_size: int = 2000  # frames encoded as the classifiers' negatives pool
    # where the pool is drawn from: "all" = the pre-training data D and every online frame,
    # labelled or not (VICE-style: the robot's own attempts are negatives); "pretraining" =
    # D only, so online frames become negatives only when a person labels them (line 14 of
    # Algorithm 1) and the unqueried frames at the goal are never taught "not done"
    pool_source: str = "all"
    # draw the classifiers' heads afresh at every retraining (False = fine-tune the last
    # ones, whose steps then add up over the run and overfit the instruction images)
    classifier_restart: bool = False


@dataclass
class BudgetConfig:
    """Online budget; ``None`` = unlimited. Training stops at the first one spent."""

    images: int | None = None
    wall_time_s: float | None = None
    passes: int | None = 10


@dataclass
class EvalConfig:
    """Evaluation: trials on new seeds, no feedback."""

    trials: int = 10
    seed: int = 10_000
    videos: int = 3
    max_tries: int | None = None  # per stage; None = K
    video_format: str = "gif"
    fps: int = 10
    # job=evaluate only: write there instead of <run>/eval, leaving the run's own
    # evaluation, report and results.json as they are (None = <run>/eval)
    out: str | None = None
    # planner settings at evaluation over ``cfg.planner`` (None values: as in training);
    # a look-ahead that the run's training does not share (docs/diagnose.md)
    planner: dict[str, Any] = field(default_factory=dict)
    # job=evaluate only, with ``out``: task keyword arguments the evaluation's lab takes
    # over ``task.sim``'s (a second look under a stricter predicate, e.g. cup retrieval's
    # handle_grasp=between); the run's phases and checkpoint stay those of ``task.sim``
    task_sim: dict[str, Any] = field(default_factory=dict)

    def planner_overrides(self) -> dict[str, Any]:
        """The evaluation planner's settings that are set (null: as the training planner)."""
        return {k: v for k, v in dict(self.planner or {}).items() if v is not None}


@dataclass
class AlgorithmConfig:
    """Hyperparameters of Algorithm 1 (paper: alpha=0.8, K=3)."""

    alpha: float = 0.8
    # A forward attempt in the loop stops and asks the person once C_goal passes this
    # (None = alpha, the paper). Lower, the loop asks on the grasps its C_i still doubts
    # and, on a "yes", goes on to practise the next stage from there; the resets (C_0 or
    # C_{i-1} above alpha) and the evaluation keep alpha (docs/diagnose.md)
    ask_above: float | None = None
    K: int = 3
    attempt_steps: int = 30  # MPC steps per attempt (forward)
    reset_steps: int | None = None  # MPC steps per reset; None = attempt_steps
    stop_on_threshold: bool = True  # end an attempt as soon as C_goal > alpha
    # where it ends then: "first" frame above alpha; "peak": keep going while C_goal
    # rises and stop on the first frame where it falls (the frame after the peak);
    # "twice": on the second frame in a row above alpha; or a list, one rule per stage
    # 1..S (the initial state, the reverse pass's last goal, stops at "first")
    stop_at: str | tuple[str, ...] = "first"
    explore_steps: int = 10
    explore_queries: int = 3
    explore_scale: float = 0.5  # random action magnitude in EXPLORE
    explore_hold_grip: bool = False  # one gripper command for the whole EXPLORE segment
    explore_negatives: bool = True  # EXPLORE frames answered "no" become negatives too
    # An EXPLORE frame answered "yes" is a confirmed goal state the robot is in right now:
    # end EXPLORE there and move on to the next stage, as after an attempt's "yes" (False =
    # the paper: label it, then reset). A loop whose C_i rarely passes alpha on its own
    # grasps otherwise never reaches stage i+1 to practise it (docs/diagnose.md)
    advance_on_explore_yes: bool = False
    reset_after_failure: bool = True  # after a "no", reset with C_{stage-1} (paper §IV-B text)
    reverse: bool = True  # run the algorithm in reverse after the last stage
    reliable_passes: int = 2  # stop after this many consecutive clean forward passes
    # After a confirmed success, the robot's own frames this many steps before it (same
    # episode, planned towards the same stage) become soft positives decay**k for C_stage:
    # the slope along the approach the planner actually takes, which a "no" elsewhere does
    # not undo (0 = the paper; needs classifiers whose add_positives takes ``targets``)
    hindsight_positives: int = 0
    hindsight_decay: float = 0.7
    # After an attempt whose C_goal never passed alpha, show the person the attempt's frame
    # with the highest C_goal (a replayed image) when that C is above this; the answer
    # labels that frame a goal image or a negative. A strict C_goal that stays under alpha
    # near the goal otherwise never asks, so it never gets the robot's own goal images
    # (None = never: the paper; docs/diagnose.md, "Asking at the attempt's peak")
    query_peak_above: float | None = None
    # After a "yes" to the peak frame, ask about the robot's current frame too: a "yes"
    # there is a success like one above alpha (a goal image, the next stage), a "no" a
    # negative before the reset. The peak's "yes" alone only labels a replayed frame, so a
    # loop whose C_i stays under alpha in training never reaches stage i+1 to practise it
    # (False = only the label; needs query_peak_above; docs/diagnose.md)
    advance_on_peak_yes: bool = False
    seed: int = 0
    progress: bool = True
    retrain: RetrainConfig = field(default_factory=RetrainConfig)
    budget: BudgetConfig = field(default_factory=BudgetConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        if isinstance(self.retrain, dict):
            self.retrain = RetrainConfig(**self.retrain)
        if isinstance(self.budget, dict):
            self.budget = BudgetConfig(**self.budget)
        if isinstance(self.eval, dict):
            self.eval = EvalConfig(**self.eval)
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {self.alpha}")
        if not isinstance(self.stop_at, str):
            self.stop_at = tuple(self.stop_at)
        rules = (self.stop_at,) if isinstance(self.stop_at, str) else self.stop_at
        if not rules or any(r not in STOP_AT for r in rules):
            raise ValueError(f"algorithm.stop_at must be one of {STOP_AT}, or a list of them "
                             f"(one per stage), got {self.stop_at!r}")
        for name in ("K", "attempt_steps", "reliable_passes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.explore_steps < 0 or self.explore_queries < 0:
            raise ValueError("explore_steps and explore_queries must be >= 0")
        if self.explore_queries > 0 and self.explore_steps == 0:
            raise ValueError("explore_queries > 0 needs explore_steps > 0 (queries are spread "
                             "over the exploration steps)")
        if self.retrain.every < 1:
            raise ValueError(f"retrain.every must be >= 1, got {self.retrain.every}")
        if self.hindsight_positives < 0 or not 0.0 < self.hindsight_decay <= 1.0:
            raise ValueError(f"need hindsight_positives >= 0 and hindsight_decay in (0, 1], "
                             f"got {self.hindsight_positives}, {self.hindsight_decay}")
        if self.ask_above is not None and not 0.0 < self.ask_above <= self.alpha:
            raise ValueError(f"ask_above must be in (0, alpha={self.alpha}] or null, got "
                             f"{self.ask_above}: above alpha the evaluation would stop before "
                             f"the loop ever asks")
        if self.query_peak_above is not None and not (
                0.0 <= self.query_peak_above < self.ask_threshold):
            raise ValueError(f"query_peak_above must be in [0, {self.ask_threshold}) (alpha, or "
                             f"ask_above when set) or null, got {self.query_peak_above}: "
                             f"above it the attempt asks anyway")
        if self.advance_on_peak_yes and self.query_peak_above is None:
            raise ValueError("advance_on_peak_yes needs query_peak_above: without a question "
                             "about the attempt's peak there is no \"yes\" to follow up")
        if self.retrain.pool_source not in ("all", "pretraining"):
            raise ValueError(f"retrain.pool_source must be 'all' or 'pretraining', got "
                             f"{self.retrain.pool_source!r}")

    @property
    def ask_threshold(self) -> float:
        """Where a forward attempt of the loop stops and asks: ``ask_above``, else alpha."""
        return self.alpha if self.ask_above is None else self.ask_above

    def stop_rule(self, goal: int) -> str:
        """Where an attempt towards ``goal`` stops (``stop_at``'s rule for that stage)."""
        if isinstance(self.stop_at, str):
            return self.stop_at
        if goal == 0:
            return "first"
        if not 1 <= goal <= len(self.stop_at):
            raise ValueError(f"algorithm.stop_at={list(self.stop_at)} has no rule for stage "
                             f"{goal}: it needs one per stage")
        return self.stop_at[goal - 1]


def algorithm_config(**kwargs: Any) -> AlgorithmConfig:
    """Hydra target for ``conf/algorithm/*.yaml`` (nested dicts become the sub-configs)."""
    kwargs = {k: (dict(v) if hasattr(v, "items") else v) for k, v in kwargs.items()}
    return AlgorithmConfig(**kwargs)


# ---------------------------------------------------------------------------------------------
# Shared MPC helpers (trainer and evaluation)
# ---------------------------------------------------------------------------------------------


def encode_one(model: Model, pixels: torch.Tensor) -> torch.Tensor:
    """Latent [1, D] of one uint8 frame [H, W, 3]."""
    with torch.no_grad():
        return model.encode(torch.as_tensor(pixels)[None])


def classifier_prob(classifiers: Classifiers, latent: torch.Tensor, stage: int) -> float:
    with torch.no_grad():
        return float(classifiers.prob(latent, stage).reshape(-1)[0])


def log_prob_reward(classifiers: Classifiers, stage: int) -> Callable[[torch.Tensor], torch.Tensor]:
    """reward_fn for the planner: log C_stage, the classifier's own log-probability (a
    ``log(clamp(C))`` would go flat wherever C < the clamp, i.e. far from the goal)."""

    def reward(latents: torch.Tensor) -> torch.Tensor:
        flat = latents.reshape(-1, latents.shape[-1])
        return classifiers.log_prob(flat, stage).reshape(latents.shape[:-1])

    return reward


def plan_action(planner: Planner, classifiers: Classifiers, latent: torch.Tensor, stage: int,
                action_dim: int) -> torch.Tensor:
    """One MPC step: the planner's first action, checked and clamped to [-1, 1]^A."""
    with torch.no_grad():
        action = torch.as_tensor(planner.plan(latent, log_prob_reward(classifiers, stage)))
    action = action.reshape(-1).to(torch.float32)
    if action.numel() != action_dim:
        raise ValueError(f"planner returned {action.numel()} action values, env wants {action_dim}")
    return action.clamp(-1.0, 1.0)


# what a transformed env adds to its observations: derived by the current model, never stored
DERIVED_KEYS = (keys.LATENT, keys.REWARD)


STOP_AT = ("first", "peak", "twice")


class Segment(NamedTuple):
    """How an MPC segment ended (:func:`mpc_segment`)."""

    highest: float   # the highest C_goal seen on the frames it planned from
    completed: bool  # False: ``act`` ended it (an unrecoverable state at evaluation)
    stopped: bool    # its stop rule fired: the robot says "done" here, whatever C_goal
                     # reads on this frame (``peak`` stops on a frame lower than the last)


def mpc_segment(steps: int, prob: Callable[[], float], act: Callable[[], bool], alpha: float,
                stop_on_threshold: bool = True, track_highest: bool = True,
                stop_at: str = "first") -> Segment:
    """The MPC segment that Algorithm 1 and the evaluation both run: up to ``steps`` env
    steps towards one goal. Before each step ``prob()`` scores the current frame with C_goal;
    once it is above ``alpha`` (with ``stop_on_threshold``) the segment stops early: on that
    frame (``stop_at="first"``); with ``"peak"``, on the first later frame whose C_goal
    is lower than the frame before (so the robot does not stop on the rim of the region C
    calls done); with ``"twice"``, on the second frame in a row above ``alpha`` (one
    frame's spike, a gripper passing in front of the goal, does not end the segment).
    ``act()`` plans, executes one action and returns False when the segment must end (an
    unrecoverable state at evaluation). Returns a :class:`Segment`. Its ``stopped`` is what
    a caller must read to know the rule fired: the frame ``peak`` stops on can read at or
    below ``alpha``, so testing that frame against ``alpha`` again would take the stop
    back. The segment's last frame (after its last action) is not scored here. Without
    ``stop_on_threshold`` and ``track_highest`` the frames are not scored at all
    (evaluation needs no diagnostic)."""
    if stop_at not in STOP_AT:
        raise ValueError(f"stop_at must be one of {STOP_AT}, got {stop_at!r}")
    highest, previous, armed = 0.0, None, False
    for _ in range(int(steps)):
        if stop_on_threshold or track_highest:
            p = float(prob())
            highest = max(highest, p)
            if stop_on_threshold:
                if stop_at == "twice":
                    if p > alpha and previous is not None and previous > alpha:
                        return Segment(highest, True, True)
                else:
                    armed = armed or p > alpha
                    if armed and (stop_at == "first" or (previous is not None and p < previous)):
                        return Segment(highest, True, True)
            previous = p
        if not act():
            return Segment(highest, False, False)
    return Segment(highest, True, False)


def _state_td(state: dict[str, Any]) -> TensorDict:
    return TensorDict({k: torch.as_tensor(v) for k, v in state.items()
                       if k not in DERIVED_KEYS}, batch_size=[])


def observed_latent(model: Model, pixels: torch.Tensor, state: dict[str, Any],
                    fresh: bool = True) -> torch.Tensor:
    """Latent ``[1, D]`` of the current frame: the env's (its ``LatentEncode``) when it has
    one and it is ``fresh`` (no model update since the frame was encoded), else encoded now."""
    latent = state.get(keys.LATENT)
    if latent is None or not fresh:
        return encode_one(model, pixels)
    return torch.as_tensor(latent).reshape(1, -1)


def _frame_td(pixels: torch.Tensor, state: dict[str, Any]) -> TensorDict:
    return TensorDict({keys.PIXELS: torch.as_tensor(pixels), keys.STATE: _state_td(state)},
                      batch_size=[])


class _Intervention(Exception):
    """Raised inside an attempt when the env turned unrecoverable and was reset by 'a person'."""


QUERY_LOG = "queries.jsonl"
ATTEMPT_LOG = "attempts.jsonl"
DATA_DIR = "online_data"


# ---------------------------------------------------------------------------------------------
# The trainer
# ---------------------------------------------------------------------------------------------


class StageWiseTrainer:
    """Algorithm 1 with the reverse pass, repeated until reliable or out of budget.

    Args:
        env, model, classifiers, planner: the components (protocols above), already
            pre-trained as Algorithm 1 requires.
        oracle: answers success queries (:mod:`avid_rl.learning.oracles`).
        cfg: :class:`AlgorithmConfig`.
        run_dir: folder for ``checkpoint.pt``, ``queries.jsonl``, ``attempts.jsonl`` and the
            online dataset (``online_data/chunk_*``, one memmap frame dataset per checkpoint).
        initial_data: the pre-training robot frames D (flat TensorDict with pixels, action,
            episode, step), used together with the online data when retraining.
        resume: ``"auto"`` (resume when a checkpoint exists), ``True`` (must exist) or
            ``False`` (start over, deleting this run's online data and logs).
        step_callback: called as ``step_callback(trainer)`` after every env step (progress
            hooks, tests that simulate a crash).
        logger: a TorchRL logger: ``algorithm/*`` scalars per attempt (C at its end, the
            highest C seen, images, key presses) and ``classifiers/loss_stage<i>`` per
            retraining; ``None`` logs to ``attempts.jsonl`` only.

    Online frames have keys ``pixels``, ``action`` (taken at that frame), ``episode`` (a new
    one after each env reset), ``step``, ``stage`` (the stage whose classifier drove that
    step: the goal), ``label`` (1 confirmed success, 0 labelled failure, -1 none) and the
    privileged ``state`` entries.
    """

    def __init__(self, env: Env, model: Model, classifiers: Classifiers, planner: Planner,
                 oracle: FeedbackOracle, cfg: AlgorithmConfig, run_dir: str | os.PathLike,
                 initial_data: TensorDict | None = None, resume: bool | str = "auto",
                 step_callback: Callable[[StageWiseTrainer], None] | None = None,
                 logger: Any = None) -> None:
        self.env, self.model, self.classifiers, self.planner = env, model, classifiers, planner
        self.oracle, self.cfg = oracle, cfg
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.initial_data = initial_data
        self.step_callback = step_callback
        self.logger = logger
        self.num_stages = int(env.num_stages)
        self.action_dim = int(env.action_dim)
        if self.num_stages < 1:
            raise ValueError(f"env.num_stages must be >= 1, got {self.num_stages}")
        if cfg.retrain.classifier_restart \
                and "restart" not in inspect.signature(classifiers.fit).parameters:
            raise ValueError(f"retrain.classifier_restart needs classifiers whose fit() takes "
                             f"restart=; {type(classifiers).__name__} does not")
        self.np_rng = np.random.default_rng(cfg.seed)
        self._peak: tuple[float, torch.Tensor, dict[str, Any]] | None = None  # this attempt's
        self._chunks: list[TensorDict] = []
        self._pending: list[TensorDict] = []
        self._t0 = time.monotonic()
        ckpt = self.run_dir / CHECKPOINT
        if resume == "auto":
            resume = ckpt.is_file()
        if resume:
            if not ckpt.is_file():
                raise FileNotFoundError(f"resume requested but no checkpoint at {str(ckpt)!r}")
            self._load(ckpt)
        else:
            self._fresh()

    # -- setup -------------------------------------------------------------------------------
    def _fresh(self) -> None:
        shutil.rmtree(self.run_dir / DATA_DIR, ignore_errors=True)
        for name in (QUERY_LOG, ATTEMPT_LOG, CHECKPOINT):
            (self.run_dir / name).unlink(missing_ok=True)
        random.seed(self.cfg.seed)
        np.random.seed(self.cfg.seed % 2**32)
        torch.manual_seed(self.cfg.seed)
        self.counters: dict[str, int] = {
            "stage": 1, "reverse": 0, "attempts": 0, "total_attempts": 0, "pass": 0,
            "pass_clean": 1, "clean_streak": 0, "retrain_triggers": 0, "retrains": 0,
            "k_exhausted": 0, "manual_interventions": 0, "images": 0, "episode": 0, "step": 0,
            "env_resets": 0, "stages_completed": 0, "attempt_log_lines": 0,
        }
        self.wall_s = 0.0
        self.done_reason: str | None = None
        self.goal_images: dict[int, list[torch.Tensor]] = {}
        self.negative_images: dict[int, list[torch.Tensor]] = {}
        self._reset_env()
        self.oracle.open_log(self.run_dir / QUERY_LOG, keep_lines=0)
        self._attempt_log = (self.run_dir / ATTEMPT_LOG).open("a")

    def _reset_env(self) -> None:
        seed = self.cfg.seed + 7919 * self.counters["env_resets"]
        pixels, state = self.env.reset(seed=seed)
        self.counters["env_resets"] += 1
        self.counters["images"] += 1
        self.counters["step"] = 0
        self._current = (torch.as_tensor(pixels), dict(state))
        self._current_label = -1
        self._current_goal = self.counters["stage"]
        self._obs_fresh = True  # its latent / reward were made by the current model

    # -- the loop ----------------------------------------------------------------------------
    @property
    def stage(self) -> int:
        return self.counters["stage"]

    @property
    def reverse(self) -> bool:
        return bool(self.counters["reverse"])

    def finished(self) -> bool:
        """True once reliable or a budget is spent (``done_reason`` says which)."""
        b, c = self.cfg.budget, self.counters
        if self.done_reason is None:
            if c["clean_streak"] >= self.cfg.reliable_passes:
                self.done_reason = "reliable"
            elif b.passes is not None and c["pass"] >= b.passes:
                self.done_reason = "budget.passes"
            elif b.images is not None and c["images"] >= b.images:
                self.done_reason = "budget.images"
            elif b.wall_time_s is not None and self._wall() >= b.wall_time_s:
                self.done_reason = "budget.wall_time_s"
        return self.done_reason is not None

    def run(self, max_attempts: int | None = None) -> dict[str, Any]:
        """Run attempts (checkpointing after each) until finished; the summary."""
        b = self.cfg.budget
        bar = tqdm(total=b.images, initial=self.counters["images"], desc="AVID online images",
                   disable=not self.cfg.progress, leave=False)
        done = 0
        try:
            while not self.finished() and (max_attempts is None or done < max_attempts):
                before = self.counters["images"]
                self.run_attempt()
                self.checkpoint()
                done += 1
                bar.update(self.counters["images"] - before)
                bar.set_postfix(pass_=self.counters["pass"], stage=self.stage,
                                rev=self.reverse, q=self.oracle.num_queries)
        finally:
            bar.close()
        if self.finished():
            self.checkpoint()
        return self.summary()

    def run_attempt(self) -> str:
        """One iteration of Algorithm 1's inner loop plus the stage bookkeeping.

        Returns the attempt's feedback: ``"success"``, ``"failure"``, ``"none"`` (threshold
        not met: reset instead) or ``"intervention"`` (env unrecoverable, reset by hand).
        """
        c, cfg = self.counters, self.cfg
        goal = self.stage
        reset_goal = goal + 1 if self.reverse else goal - 1
        attempt_index = c["total_attempts"]
        reverse, pass_index = self.reverse, c["pass"]
        c["total_attempts"] += 1
        prob = highest = float("nan")
        self._peak = None
        try:
            segment = self._mpc(goal, cfg.attempt_steps, track_peak=True,
                                alpha=cfg.ask_threshold)
            c["attempts"] += 1
            prob = self._prob_current(goal)
            self._note_peak(prob)
            highest = max(segment.highest, prob)
            if segment.stopped or prob > cfg.ask_threshold:
                success = self._query(goal, attempt_index, prob, "attempt")
                if success:
                    outcome = "success"
                    self._label_current(goal, positive=True)
                    self._hindsight_positives(goal)
                else:
                    outcome = "failure"
                    if not self.reverse:
                        c["pass_clean"] = 0
                    self._label_current(goal, positive=False)
                    advance = self._explore(goal, attempt_index)
                    self._retrain()
                    if advance:
                        self._advance()
                    elif cfg.reset_after_failure:
                        self._mpc(reset_goal, self._reset_steps())
                c["attempts"] = 0
            else:
                outcome = "none"
                if self._query_peak(goal, attempt_index) and cfg.advance_on_peak_yes \
                        and self._confirm_current(goal, attempt_index):
                    outcome = "success"
                    c["attempts"] = 0
                else:
                    self._mpc(reset_goal, self._reset_steps())
        except _Intervention:
            outcome = "intervention"
            self._after_intervention()
        else:
            if outcome == "success":
                self._advance()
            elif c["attempts"] >= cfg.K:
                c["k_exhausted"] += 1
                if not self.reverse:
                    c["pass_clean"] = 0
                self._retrain(force=True)
                c["attempts"] = 0
        self._log_attempt(attempt_index, pass_index, goal, reverse, outcome, prob, highest)
        return outcome

    def _reset_steps(self) -> int:
        return self.cfg.reset_steps if self.cfg.reset_steps is not None else self.cfg.attempt_steps

    def _advance(self) -> None:
        c = self.counters
        c["stages_completed"] += 1
        if not self.reverse:
            if c["stage"] < self.num_stages:
                c["stage"] += 1
            elif self.cfg.reverse and self.num_stages >= 1:
                c["reverse"], c["stage"] = 1, self.num_stages - 1
            else:
                # No learned way back: a person resets the scene (counted as an intervention).
                self._commit_current(end_episode=True)
                c["manual_interventions"] += 1
                self._reset_env()
                self._end_pass()
        elif c["stage"] > 0:
            c["stage"] -= 1
        else:
            self._end_pass()

    def _end_pass(self) -> None:
        c = self.counters
        c["pass"] += 1
        c["clean_streak"] = c["clean_streak"] + 1 if c["pass_clean"] else 0
        c["pass_clean"], c["reverse"], c["stage"], c["attempts"] = 1, 0, 1, 0

    def _after_intervention(self) -> None:
        c = self.counters
        c["attempts"] = 0
        if self.reverse:
            self._end_pass()  # the hand reset put the scene where the reverse pass was heading
        else:
            c["pass_clean"], c["stage"] = 0, 1

    # -- pieces of an attempt ----------------------------------------------------------------
    def _latent_current(self) -> torch.Tensor:
        pixels, state = self._current
        return observed_latent(self.model, pixels, state, fresh=self._obs_fresh)

    def _prob_current(self, stage: int) -> float:
        """C_stage of the current frame, what alpha is tested against (the success head
        where there are separate ones, as at evaluation). Never the env's reward: that is
        the planner's log C (``classifier.build.reward``, the soft head by default), which
        soft approach labels keep under alpha at the goal."""
        return classifier_prob(self.classifiers, self._latent_current(), stage)

    def _mpc(self, goal: int, steps: int, track_peak: bool = False,
             alpha: float | None = None) -> Segment:
        """MPC-CEM towards ``goal`` with log C_goal as reward; every transition is recorded.

        Stops where C_goal passes ``alpha`` (None: ``cfg.alpha``) by the stage's stop rule.
        Returns the :class:`Segment` (its highest C_goal is a diagnostic); ``track_peak``
        keeps that highest frame too (``query_peak_above``)."""
        self.planner.reset()

        def prob() -> float:
            p = self._prob_current(goal)
            if track_peak:
                self._note_peak(p)
            return p

        def act() -> bool:
            action = plan_action(self.planner, self.classifiers, self._latent_current(), goal,
                                 self.action_dim)
            self._env_step(action, goal)  # an unrecoverable state raises _Intervention
            return True

        return mpc_segment(steps, prob, act, self.cfg.alpha if alpha is None else alpha,
                           self.cfg.stop_on_threshold, stop_at=self.cfg.stop_rule(goal))

    def _note_peak(self, prob: float) -> None:
        """Keep the current frame if it is the attempt's highest C_goal so far."""
        if self.cfg.query_peak_above is None:
            return
        if self._peak is None or prob > self._peak[0]:
            pixels, state = self._current
            self._peak = (prob, pixels.clone(), dict(state))

    def _query_peak(self, goal: int, attempt_index: int) -> bool:
        """Show the person the attempt's highest-C_goal frame (``query_peak_above``) and
        label it by the answer; the robot is elsewhere by now, so it does not advance.
        Returns whether the person was asked and said "yes"."""
        if self.cfg.query_peak_above is None or self._peak is None:
            return False
        prob, pixels, state = self._peak
        self._peak = None
        if prob <= self.cfg.query_peak_above:
            return False
        success = self._query(goal, attempt_index, prob, "peak", frame=(pixels, state))
        self._label(goal, pixels, success)
        return success

    def _confirm_current(self, goal: int, attempt_index: int) -> bool:
        """After a "yes" at the peak (``advance_on_peak_yes``): is the robot still there?
        The current frame becomes a goal image (and its approach hindsight positives) or a
        negative by the answer; True means move on, as after a success above alpha."""
        success = self._query(goal, attempt_index, self._prob_current(goal), "current")
        self._label_current(goal, positive=success)
        if success:
            self._hindsight_positives(goal)
        return success

    def _explore(self, goal: int, attempt_index: int) -> bool:
        """EXPLORE: random moves from the end state, querying the oracle several times.

        Returns whether it stopped on a "yes" to move on (``advance_on_explore_yes``)."""
        cfg = self.cfg
        query_after = set(query_schedule(cfg.explore_steps, cfg.explore_queries))
        actions = explore_actions(self.np_rng, cfg.explore_steps, self.action_dim,
                                  cfg.explore_scale, hold_grip=cfg.explore_hold_grip)
        for t, action in enumerate(actions, start=1):
            self._env_step(action, goal)
            if t in query_after:
                prob = self._prob_current(goal)
                if self._query(goal, attempt_index, prob, "explore"):
                    self._label_current(goal, positive=True)
                    if cfg.advance_on_explore_yes:
                        return True
                elif self.cfg.explore_negatives:
                    self._label_current(goal, positive=False)
        return False

    def _query(self, goal: int, attempt_index: int, prob: float, kind: str,
               frame: Observation | None = None) -> bool:
        """Ask the oracle about ``frame`` (pixels, state; default the current one)."""
        frame = _frame_td(*(frame or self._current))
        return self.oracle.query(frame, goal, attempt_index, prob, kind=kind,
                                 reverse=self.reverse,
                                 extra={"pass": self.counters["pass"],
                                        "clean": bool(self.counters["pass_clean"]),
                                        "images": self.counters["images"]})

    def _label_current(self, stage: int, positive: bool) -> None:
        self._label(stage, self._current[0], positive)
        self._current_label = int(positive)

    def _label(self, stage: int, pixels: torch.Tensor, positive: bool) -> None:
        """A goal image (``positive``) or a labelled negative of C_stage."""
        if positive:
            self.goal_images.setdefault(stage, []).append(pixels.clone())
            self.classifiers.add_positives(stage, pixels[None])
        else:
            self.negative_images.setdefault(stage, []).append(pixels.clone())
            self.classifiers.add_negatives(stage, pixels[None])

    def _hindsight_positives(self, stage: int) -> None:
        """The frames that led to a confirmed success, as soft positives (see
        ``AlgorithmConfig.hindsight_positives``): k steps before it, target decay**k."""
        w = int(self.cfg.hindsight_positives)
        if w <= 0:
            return
        # newest first, and only as far back as needed: the episode is at the data's end
        parts = [*self._chunks, *([torch.stack(self._pending)] if self._pending else [])]
        found: list[torch.Tensor] = []
        for part in reversed(parts):
            mine = (part.get(keys.EPISODE) == self.counters["episode"]) \
                & (part.get(keys.STAGE) == int(stage))
            idx = torch.nonzero(mine).flatten().flip(0)[:w - len(found)]
            found += list(part.get(keys.PIXELS)[idx].unbind(0))
            if len(found) >= w or not bool((part.get(keys.EPISODE)
                                            == self.counters["episode"]).all()):
                break  # enough, or this part holds the episode's start
        if not found:
            return
        targets = self.cfg.hindsight_decay ** torch.arange(1, len(found) + 1, dtype=torch.float32)
        self.classifiers.add_positives(stage, torch.stack(found), targets=targets)

    def _env_step(self, action: torch.Tensor, goal: int) -> None:
        self._commit_current(action=action, goal=goal)
        pixels, state = self.env.step(action, goal=goal)
        self.counters["images"] += 1
        self.counters["step"] += 1
        self._current = (torch.as_tensor(pixels), dict(state))
        self._current_label = -1
        self._current_goal = goal
        self._obs_fresh = True
        unrecoverable = bool(torch.as_tensor(state.get("unrecoverable", False)).any())
        if self.step_callback is not None:
            self.step_callback(self)
        if unrecoverable:
            self._commit_current(end_episode=True)
            self.counters["manual_interventions"] += 1
            self._reset_env()
            raise _Intervention

    def _commit_current(self, action: torch.Tensor | None = None, goal: int | None = None,
                        end_episode: bool = False) -> None:
        pixels, state = self._current
        act = torch.zeros(self.action_dim) if action is None else torch.as_tensor(action)
        g = self._current_goal if goal is None else goal
        frame = TensorDict({
            keys.PIXELS: pixels.to(torch.uint8), keys.ACTION: act.to(torch.float32),
            keys.EPISODE: torch.tensor(self.counters["episode"]),
            keys.STEP: torch.tensor(self.counters["step"]),
            keys.STAGE: torch.tensor(int(g)), "label": torch.tensor(self._current_label),
            keys.STATE: _state_td(state),
        }, batch_size=[])
        self._pending.append(frame)
        if end_episode:
            self.counters["episode"] += 1

    def _retrain(self, force: bool = False) -> bool:
        """Retrain model and classifiers on D ∪ online data ∪ labels, per the schedule."""
        c, r = self.counters, self.cfg.retrain
        c["retrain_triggers"] += 1
        if not force and c["retrain_triggers"] % r.every:
            return False
        frames = self.training_frames()
        if r.model_steps > 0 and frames.shape[0] > 1:
            self.model.fit(frames, r.model_steps)
        source = frames
        if r.pool_source == "pretraining" and self.initial_data is not None \
                and self.initial_data.shape[0]:
            source = self.initial_data
        pool = source
        if source.shape[0] > r.pool_size:
            idx = torch.as_tensor(self.np_rng.choice(source.shape[0], r.pool_size,
                                                     replace=False))
            pool = source[idx]
        images = pool.get(keys.PIXELS) if pool.shape[0] else self._current[0][None, :0]
        # every stored image (instruction, goal, negatives, pool) is encoded by the encoder
        # just fine-tuned: latents are derived here, never kept
        restart = {"restart": True} if r.classifier_restart else {}
        losses = self.classifiers.fit(encode=self.model.encode, negatives_pool=images,
                                      steps=r.classifier_steps, **restart)
        self._obs_fresh = False  # the env's latent / reward of this frame predate the update
        c["retrains"] += 1
        if self.logger is not None and isinstance(losses, dict):
            for stage, loss in losses.items():
                self.logger.log_scalar(f"classifiers/loss_stage{stage}", float(loss),
                                       step=c["retrains"])
        return True

    # -- data ----------------------------------------------------------------------------------
    def online_frames(self) -> TensorDict:
        """All committed online frames so far, flat [N] (the current frame not included)."""
        parts = [*self._chunks]
        if self._pending:
            parts.append(torch.stack(self._pending))
        if not parts:
            return TensorDict({}, batch_size=[0])
        return torch.cat([p.to_tensordict() for p in parts])

    def training_frames(self) -> TensorDict:
        """D ∪ online frames on the keys the model trains on (episode ids kept distinct):
        pixels, actions, ids and, where every part has them, the robot's own sensor readings
        (``keys.PROPRIO``, the world model's proprio targets), never the rest of the state."""
        online = self.online_frames()
        cols = keys.model_columns(self.initial_data, online)
        if self.initial_data is None or self.initial_data.shape[0] == 0:
            return online.select(*cols) if online.shape[0] else online
        init = self.initial_data.select(*cols).to_tensordict()
        if not online.shape[0]:
            return init
        online = online.select(*cols).clone()
        online.set(keys.EPISODE, online.get(keys.EPISODE) + int(init.get(keys.EPISODE).max()) + 1)
        return torch.cat([init, online])

    def save_dataset(self, path: str | os.PathLike) -> Path:
        """The online frames so far as one :mod:`avid_rl.data.storage` dataset (for reuse)."""
        frames = self.online_frames()
        if not frames.shape[0]:
            raise ValueError("no online frames yet: run some attempts before save_dataset")
        meta = {"source": "avid_rl.learning.StageWiseTrainer", "run_dir": str(self.run_dir),
                "counters": dict(self.counters), "config": asdict(self.cfg)}
        return save_frames(path, frames, meta)

    # -- logs, summary -------------------------------------------------------------------------
    def _log_attempt(self, attempt_index: int, pass_index: int, goal: int, reverse: bool,
                     outcome: str, prob: float, max_prob: float) -> None:
        rec = {"attempt": attempt_index, "pass": pass_index, "stage": goal,
               "reverse": reverse, "outcome": outcome, "prob": prob, "max_prob": max_prob,
               "images": self.counters["images"], "queries": self.oracle.num_queries}
        self._attempt_log.write(json.dumps(rec) + "\n")
        self._attempt_log.flush()
        self.counters["attempt_log_lines"] += 1
        if self.logger is not None:
            for name in ("prob", "max_prob", "images", "queries"):
                value = float(rec[name])
                if math.isfinite(value):
                    self.logger.log_scalar(f"algorithm/{name}", value, step=attempt_index)
            self.logger.log_scalar("algorithm/stage", float(goal), step=attempt_index)

    def _wall(self) -> float:
        return self.wall_s + (time.monotonic() - self._t0)

    def summary(self) -> dict[str, Any]:
        """Counters for the report: key presses by outcome, images, interventions, wall time."""
        c = self.counters
        return {
            "done_reason": self.done_reason, "passes": c["pass"], "clean_streak": c["clean_streak"],
            "attempts": c["total_attempts"], "queries": self.oracle.num_queries,
            "queries_success": self.oracle.counts["success"],
            "queries_failure": self.oracle.counts["failure"],
            "key_presses": self.oracle.num_queries if self.oracle.human else 0,
            "online_images": c["images"], "manual_interventions": c["manual_interventions"],
            "retrains": c["retrains"], "k_exhausted": c["k_exhausted"],
            "goal_images": {s: len(v) for s, v in sorted(self.goal_images.items())},
            "negatives": {s: len(v) for s, v in sorted(self.negative_images.items())},
            "dataset_frames": len(self), "wall_time_s": self._wall(),
            "oracle": type(self.oracle).__name__, "stage": c["stage"],
            "reverse": bool(c["reverse"]),
        }

    def __len__(self) -> int:
        return sum(int(ch.shape[0]) for ch in self._chunks) + len(self._pending)

    # -- checkpoint / resume -------------------------------------------------------------------
    def checkpoint(self) -> Path:
        """Write the online data since the last checkpoint as a chunk, then the state, atomically.

        Order matters: the chunk lands first (atomic rename), the checkpoint file last
        (``os.replace``); a kill in between leaves an extra chunk the resume deletes.
        """
        data_dir = self.run_dir / DATA_DIR
        if self._pending:
            chunk = torch.stack(self._pending)
            path = data_dir / f"chunk_{len(self._chunks):06d}"
            save_frames(path, chunk, {"chunk": len(self._chunks), "frames": chunk.shape[0]})
            self._chunks.append(load_frames(path)[0])
            self._pending = []
        pixels, state = self._current
        stacked = {str(s): torch.stack(v) for s, v in self.goal_images.items() if v}
        negs = {str(s): torch.stack(v) for s, v in self.negative_images.items() if v}
        np_global = np.random.get_state()
        state_dict = {
            "version": 1,
            "counters": dict(self.counters),
            "wall_s": self._wall(),
            "done_reason": self.done_reason or "",
            "num_chunks": len(self._chunks),
            "query_log_lines": self.oracle.num_queries,
            "current": {"pixels": pixels.clone(), "state": {k: torch.as_tensor(v).clone()
                                                           for k, v in state.items()
                                                           if k not in DERIVED_KEYS},
                        "label": self._current_label,
                        "goal": int(self._current_goal)},
            "goal_images": stacked, "negative_images": negs,
            "model": self.model.state_dict(), "classifiers": self.classifiers.state_dict(),
            "planner_rng": (self.planner.rng_state() if hasattr(self.planner, "rng_state")
                            else None),
            "oracle": self.oracle.state_dict(), "env": self.env.snapshot(),
            "rng": {
                "python": json.dumps(random.getstate()),
                "numpy_global": json.dumps([np_global[0], np_global[1].tolist(),
                                            *[float(x) for x in np_global[2:]]]),
                "numpy_trainer": json.dumps(self.np_rng.bit_generator.state),
                "torch": torch.get_rng_state(),
                "cuda": (torch.cuda.get_rng_state_all() if torch.cuda.is_available() else []),
            },
            "config": json.dumps(asdict(self.cfg)),
        }
        path = self.run_dir / CHECKPOINT
        return save_checkpoint(state_dict, path)

    def _load(self, path: Path) -> None:
        ck = torch.load(path, weights_only=True)
        self.counters = {k: int(v) for k, v in ck["counters"].items()}
        self.wall_s = float(ck["wall_s"])
        self._t0 = time.monotonic()
        self.done_reason = ck["done_reason"] or None
        data_dir = self.run_dir / DATA_DIR
        n = int(ck["num_chunks"])
        self._chunks = []
        for i in range(n):
            self._chunks.append(load_frames(data_dir / f"chunk_{i:06d}")[0])
        if data_dir.is_dir():
            for extra in data_dir.iterdir():  # written after the checkpoint: not part of it
                if not extra.name.startswith("chunk_") or extra.name.endswith(".tmp") or \
                        int(extra.name.split("_")[1].split(".")[0]) >= n:
                    shutil.rmtree(extra, ignore_errors=True)
        cur = ck["current"]
        self._current = (cur["pixels"], dict(cur["state"]))
        self._current_label = int(cur["label"])
        self._current_goal = int(cur["goal"])
        self._obs_fresh = True  # derived keys are not checkpointed: encoded afresh
        self.goal_images = {int(s): list(v.unbind(0)) for s, v in ck["goal_images"].items()}
        self.negative_images = {int(s): list(v.unbind(0)) for s, v in ck["negative_images"].items()}
        self.model.load_state_dict(ck["model"])
        self.classifiers.load_state_dict(ck["classifiers"])
        if ck.get("planner_rng") is not None and hasattr(self.planner, "set_rng_state"):
            self.planner.set_rng_state(ck["planner_rng"])
        self.oracle.load_state_dict(ck["oracle"])
        self.env.restore(ck["env"])
        rng = ck["rng"]
        py = json.loads(rng["python"])
        random.setstate((py[0], tuple(py[1]), py[2]))
        g = json.loads(rng["numpy_global"])
        np.random.set_state((g[0], np.asarray(g[1], dtype=np.uint32), int(g[2]), int(g[3]), g[4]))
        self.np_rng.bit_generator.state = json.loads(rng["numpy_trainer"])
        torch.set_rng_state(rng["torch"])
        if rng["cuda"] and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(rng["cuda"])
        self.oracle.open_log(self.run_dir / QUERY_LOG, keep_lines=int(ck["query_log_lines"]))
        _truncate_lines(self.run_dir / ATTEMPT_LOG, self.counters["attempt_log_lines"])
        self._attempt_log = (self.run_dir / ATTEMPT_LOG).open("a")

    def close(self) -> None:
        """Close the logs (the trainer keeps them open for append while it runs)."""
        self.oracle.close_log()
        self._attempt_log.close()

    def __enter__(self) -> StageWiseTrainer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()



def _truncate_lines(path: Path, keep: int) -> None:
    lines = path.read_text().splitlines(keepends=True) if path.exists() else []
    if len(lines) < keep:
        raise ValueError(f"{str(path)!r} has {len(lines)} lines, checkpoint expects {keep}")
    atomic_write_text(path, "".join(lines[:keep]))


def load_checkpoint(run_dir: str | os.PathLike) -> dict[str, Any]:
    """A trainer checkpoint as a plain dict (weights_only load; FileNotFoundError if absent)."""
    path = Path(run_dir)
    if path.is_dir():
        path = path / CHECKPOINT
    if not path.is_file():
        raise FileNotFoundError(f"no trainer checkpoint at {str(path)!r}")
    return torch.load(path, weights_only=True)


def load_trained(run_dir: str | os.PathLike, model: torch.nn.Module,
                 classifiers: torch.nn.Module) -> dict[str, Any]:
    """Load a trainer checkpoint's model and classifiers (the state after Algorithm 1's
    online loop) into ``model`` and ``classifiers`` in place; returns the checkpoint."""
    ck = load_checkpoint(run_dir)
    model.load_state_dict(ck["model"])
    classifiers.load_state_dict(ck["classifiers"])
    return ck
