"""Algorithm 1's stage machine on tiny deterministic stand-ins; checkpoint/resume exactness."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from avid_rl import keys
from avid_rl.data.storage import load_frames
from avid_rl.learning.explore import query_schedule
from avid_rl.learning.oracles import FeedbackOracle, NoisyOracle, SimOracle
from avid_rl.learning.stagewise import (
    AlgorithmConfig,
    Classifiers,
    Env,
    Model,
    Planner,
    StageWiseTrainer,
    load_checkpoint,
    mpc_segment,
)
from avid_rl.testing.toy import (
    KernelClassifiers,
    LineSearchPlanner,
    PointModel,
    PointWorld,
    make_toy,
    point_latent,
)

ROOT = Path(__file__).resolve().parent.parent


class FixedClassifiers(KernelClassifiers):
    """Returns ``level`` for every stage; records calls (planning, labels, fits)."""

    def __init__(self, num_stages: int, level: float) -> None:
        super().__init__({s: [0.0] for s in range(num_stages + 1)})
        self.level = level
        self.calls: list[tuple[str, int]] = []
        self.fits = 0

    def prob(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        return torch.full((latent.reshape(-1, latent.shape[-1]).shape[0],), self.level)

    def add_positives(self, stage: int, latents: torch.Tensor) -> None:
        self.calls.append(("pos", stage))

    def add_negatives(self, stage: int, latents: torch.Tensor) -> None:
        self.calls.append(("neg", stage))

    def fit(self, encode, negatives_pool: torch.Tensor, steps: int) -> None:
        self.fits += 1


class CountingModel(PointModel):
    def __init__(self) -> None:
        super().__init__()
        self.fit_sizes: list[int] = []

    def fit(self, frames, steps: int) -> None:
        self.fit_sizes.append(frames.shape[0])
        super().fit(frames, steps)


class AnswerList(FeedbackOracle):
    """Answers from a list (then ``default``), whatever the frame shows."""

    def __init__(self, answers: list[bool], default: bool = True) -> None:
        super().__init__()
        self.answers, self.default = list(answers), default
        self.asked: list[tuple[int, str, bool]] = []

    def answer(self, frame, stage, attempt, prob, *, kind, reverse, truth):
        self.asked.append((stage, kind, reverse))
        return self.answers.pop(0) if self.answers else self.default


def small_cfg(**kw) -> AlgorithmConfig:
    base = dict(attempt_steps=4, explore_steps=3, explore_queries=3, stop_on_threshold=False,
                progress=False, retrain={"model_steps": 1, "classifier_steps": 1},
                budget={"passes": None})
    base.update(kw)
    return AlgorithmConfig(**base)


def machine(tmp_path, level: float, answers: list[bool], **kw):
    world = make_toy()[0]
    model = CountingModel()
    clf = FixedClassifiers(world.num_stages, level)
    oracle = AnswerList(answers)
    tr = StageWiseTrainer(world, model, clf, LineSearchPlanner(model), oracle, small_cfg(**kw),
                          tmp_path / "run")
    return tr, model, clf, oracle


def attempt_log(tr: StageWiseTrainer) -> list[dict]:
    return [json.loads(x) for x in (tr.run_dir / "attempts.jsonl").read_text().splitlines()]


@pytest.mark.parametrize("stop_at, steps_taken", [("first", 2), ("peak", 5)])
def test_an_attempt_stops_on_the_first_frame_above_alpha_or_past_the_peak(
        stop_at: str, steps_taken: int) -> None:
    scores = iter([0.1, 0.5, 0.85, 0.9, 0.95, 0.9, 0.99, 0.99])
    acted = []
    highest, completed, stopped = mpc_segment(8, lambda: next(scores),
                                              lambda: acted.append(1) or True,
                                              alpha=0.8, stop_at=stop_at)
    assert completed and stopped and len(acted) == steps_taken  # "peak": the 0.9 after 0.95
    assert highest == (0.85 if stop_at == "first" else 0.95)
    with pytest.raises(ValueError, match="stop_at"):
        AlgorithmConfig(stop_at="top")


@pytest.mark.parametrize("stop_at, steps_taken, highest_seen",
                         [("first", 1, 0.85), ("peak", 2, 0.85), ("twice", 4, 0.95)])
def test_twice_stops_on_two_frames_in_a_row_above_alpha_not_on_a_spike(
        stop_at: str, steps_taken: int, highest_seen: float) -> None:
    scores = iter([0.1, 0.85, 0.5, 0.9, 0.95, 0.9, 0.99, 0.99])  # one frame's spike at 0.85
    acted = []
    highest, completed, stopped = mpc_segment(8, lambda: next(scores),
                                              lambda: acted.append(1) or True,
                                              alpha=0.8, stop_at=stop_at)
    # "peak" stops on the 0.5 after the spike: below alpha, and still a stop
    assert completed and stopped and len(acted) == steps_taken and highest == highest_seen
    never = mpc_segment(3, lambda: 0.1, lambda: True, alpha=0.8, stop_at=stop_at)
    assert never.completed and not never.stopped and never.highest == 0.1
    assert AlgorithmConfig(stop_at="twice").stop_at == "twice"


def test_stop_at_takes_one_rule_per_stage() -> None:
    """algorithm.stop_at=[first, twice, ...]: each stage stops by its own rule (a grasp is
    a moment, a drawer passes alpha while it is still coming out); the initial state, the
    reverse pass's last goal, stops at the first frame above alpha."""
    cfg = AlgorithmConfig(stop_at=["first", "twice", "peak"])
    assert [cfg.stop_rule(g) for g in range(4)] == ["first", "first", "twice", "peak"]
    assert AlgorithmConfig().stop_rule(2) == "first"
    with pytest.raises(ValueError, match="no rule for stage 4"):
        cfg.stop_rule(4)
    with pytest.raises(ValueError, match="stop_at"):
        AlgorithmConfig(stop_at=[])


def test_stand_ins_satisfy_protocols() -> None:
    world, model, clf, planner = make_toy()
    assert isinstance(world, Env) and isinstance(model, Model)
    assert isinstance(clf, Classifiers) and isinstance(planner, Planner)


def test_success_moves_on_then_reverse_pass(tmp_path) -> None:
    tr, model, clf, oracle = machine(tmp_path, level=0.9, answers=[])
    outcomes = [tr.run_attempt() for _ in range(6)]
    assert outcomes == ["success"] * 6
    # forward 1, 2, 3, then reverse back to 2, 1, 0: one pass
    assert [(s, r) for s, _, r in oracle.asked] == [(1, False), (2, False), (3, False),
                                                   (2, True), (1, True), (0, True)]
    assert tr.counters["pass"] == 1 and tr.stage == 1 and not tr.reverse
    assert {s: len(v) for s, v in tr.goal_images.items()} == {0: 1, 1: 2, 2: 2, 3: 1}
    assert ("pos", 3) in clf.calls and not any(c[0] == "neg" for c in clf.calls)
    assert model.fit_sizes == [] and clf.fits == 0  # no retraining on success
    assert len(tr) == 6 * 4  # every executed transition is in the dataset
    assert tr.counters["clean_streak"] == 1
    saved, meta = load_frames(tr.save_dataset(tmp_path / "online"))
    assert saved.shape[0] == 24 and saved.get("pixels").dtype == torch.uint8
    assert saved.get("label").tolist().count(1) == 5  # positives; the 6th is the live frame
    assert meta["counters"]["pass"] == 1
    tr.close()


def test_failure_triggers_explore_negative_retrain_and_reset(tmp_path) -> None:
    # attempt query "no"; EXPLORE's 3 queries: yes, no, no; then yes for the next attempt
    tr, model, clf, oracle = machine(tmp_path, level=0.9, answers=[False, True, False, False])
    assert tr.run_attempt() == "failure"
    assert oracle.asked == [(1, "attempt", False)] + [(1, "explore", False)] * 3
    assert clf.calls == [("neg", 1), ("pos", 1), ("neg", 1), ("neg", 1)]
    assert len(tr.negative_images[1]) == 3 and len(tr.goal_images[1]) == 1
    assert len(model.fit_sizes) == 1 and clf.fits == 1  # retrained once
    frames = tr.online_frames()
    # MPC towards 1 (4 steps), EXPLORE around 1 (3 steps), then the reset with C_0 (4 steps)
    assert frames.get("stage").tolist() == [1] * 7 + [0] * 4
    assert tr.counters["attempts"] == 0 and tr.stage == 1  # attempts reset after a query
    assert tr.counters["pass_clean"] == 0
    assert tr.run_attempt() == "success" and tr.stage == 2
    tr.close()


def test_an_explore_yes_moves_on_from_where_the_robot_is(tmp_path) -> None:
    """algorithm.advance_on_explore_yes: the attempt's "no", then EXPLORE's first query
    "no" and its second "yes": EXPLORE ends on that confirmed goal frame, the classifiers
    are retrained, and the robot goes on with stage 2 from there instead of resetting."""
    tr, model, clf, oracle = machine(tmp_path, level=0.9, answers=[False, False, True],
                                     advance_on_explore_yes=True)
    assert tr.run_attempt() == "failure"
    assert oracle.asked == [(1, "attempt", False)] + [(1, "explore", False)] * 2
    assert clf.calls == [("neg", 1), ("neg", 1), ("pos", 1)] and clf.fits == 1
    # MPC towards 1 (4 steps), 2 EXPLORE steps up to the "yes", and no reset with C_0
    assert tr.online_frames().get("stage").tolist() == [1] * 6
    assert tr.stage == 2 and tr.counters["stages_completed"] == 1
    assert tr.counters["pass_clean"] == 0  # the pass had a "no": not a clean one
    tr.close()


def test_ask_above_asks_below_alpha_in_the_loop_and_keeps_alpha_for_the_resets(tmp_path) -> None:
    """algorithm.ask_above: with C = 0.5 everywhere and alpha 0.8, the paper's loop never
    asks; with ask_above 0.4 the attempt stops on its first frame and asks, a "yes" moves on
    to stage 2, and after a "no" there the reset towards C_1 still runs to alpha (all its
    steps, as 0.5 never passes 0.8)."""
    paper, *_ = machine(tmp_path / "paper", level=0.5, answers=[], stop_on_threshold=True)
    assert paper.run_attempt() == "none" and paper.oracle.num_queries == 0
    paper.close()
    tr, _, clf, oracle = machine(tmp_path, level=0.5, answers=[True] + [False] * 4,
                                 stop_on_threshold=True, ask_above=0.4)
    assert tr.run_attempt() == "success" and tr.stage == 2
    assert tr.run_attempt() == "failure" and tr.stage == 2
    assert oracle.asked == [(1, "attempt", False), (2, "attempt", False)] + [
        (2, "explore", False)] * 3
    # no MPC step before either stop, EXPLORE around 2 (3 steps), the reset with C_1 (4)
    assert tr.online_frames().get("stage").tolist() == [2] * 3 + [1] * 4
    tr.close()
    with pytest.raises(ValueError, match="ask_above"):
        small_cfg(ask_above=0.9)  # alpha 0.8
    with pytest.raises(ValueError, match="query_peak_above"):
        small_cfg(ask_above=0.4, query_peak_above=0.5)


def test_retraining_schedule_every_second_trigger(tmp_path) -> None:
    tr, model, clf, _ = machine(tmp_path, level=0.9, answers=[False] * 8,
                                retrain={"every": 2, "model_steps": 1, "classifier_steps": 1})
    tr.run_attempt()
    assert clf.fits == 0
    tr.run_attempt()
    assert clf.fits == 1 and len(model.fit_sizes) == 1
    tr.close()


def test_threshold_miss_resets_and_K_limits(tmp_path) -> None:
    tr, model, clf, oracle = machine(tmp_path, level=0.5, answers=[], K=3)
    outcomes = [tr.run_attempt() for _ in range(7)]
    assert outcomes == ["none"] * 7
    assert oracle.num_queries == 0
    stages = tr.online_frames().get("stage").tolist()
    assert stages == ([1] * 4 + [0] * 4) * 7  # every miss: forward with C_1, reset with C_0
    assert tr.counters["k_exhausted"] == 2 and clf.fits == 2  # after attempts 3 and 6
    assert tr.counters["attempts"] == 1 and tr.stage == 1
    tr.close()


def test_reliable_passes_stop_and_summary(tmp_path) -> None:
    tr, *_ = machine(tmp_path, level=0.9, answers=[], reliable_passes=2)
    summary = tr.run()
    assert summary["done_reason"] == "reliable" and summary["passes"] == 2
    assert summary["queries_success"] == 12 and summary["queries_failure"] == 0
    assert summary["attempts"] == 12 and summary["online_images"] == 12 * 4 + 1
    assert (tr.run_dir / "checkpoint.pt").is_file()
    tr.close()


def test_no_reverse_counts_manual_reset(tmp_path) -> None:
    tr, *_ = machine(tmp_path, level=0.9, answers=[], reverse=False)
    for _ in range(3):
        tr.run_attempt()
    assert tr.counters["pass"] == 1 and tr.counters["manual_interventions"] == 1
    tr.close()


def test_unrecoverable_state_counts_intervention(tmp_path) -> None:
    world, model, _, _ = make_toy(trap=(0.0, 0.02))
    cfg = small_cfg(explore_steps=0, explore_queries=0)
    clf = FixedClassifiers(world.num_stages, 0.5)  # never queries: forward then reset

    class Downhill(LineSearchPlanner):  # always move left, into the trap
        def plan(self, latent, reward_fn):
            return torch.tensor([-1.0, 0, 0, 0])

    tr = StageWiseTrainer(world, model, clf, Downhill(model), SimOracle(), cfg, tmp_path / "r")
    assert tr.run_attempt() == "intervention"
    assert tr.counters["manual_interventions"] == 1 and tr.stage == 1
    assert tr.counters["episode"] == 1 and tr.counters["pass_clean"] == 0
    assert world.x == world.start  # the env was reset
    tr.close()


def test_image_budget_stops(tmp_path) -> None:
    tr, *_ = machine(tmp_path, level=0.5, answers=[], budget={"images": 20, "passes": None})
    summary = tr.run()
    assert summary["done_reason"] == "budget.images" and summary["online_images"] >= 20
    tr.close()


def test_learning_on_toy_world_reaches_reliability(tmp_path) -> None:
    world, model, clf, planner = make_toy(bias=(0.0, 0.06, 0.0))
    cfg = AlgorithmConfig(attempt_steps=15, explore_steps=6, explore_queries=3, progress=False,
                          budget={"passes": 8, "images": 3000})
    tr = StageWiseTrainer(world, model, clf, planner, SimOracle(), cfg, tmp_path / "run")
    summary = tr.run()
    assert summary["done_reason"] == "reliable"
    assert summary["queries_failure"] > 0  # the biased stage-2 classifier was corrected
    assert abs(float(model.gain) - world.gain) < 1e-2  # model fitted from online data
    tr.close()


def toy_trainer(run_dir: Path, callback=None) -> StageWiseTrainer:
    world, model, clf, planner = make_toy(bias=(0.0, 0.06, 0.0), noise=0.01)
    cfg = AlgorithmConfig(attempt_steps=10, explore_steps=6, explore_queries=3, progress=False,
                          reliable_passes=3, budget={"passes": 4, "images": 300})
    return StageWiseTrainer(world, model, clf, planner, NoisyOracle(p=0.05, seed=3), cfg,
                            run_dir, step_callback=callback)


def _strip(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "time"} for r in records]


def run_outputs(run_dir: Path, tr: StageWiseTrainer) -> dict:
    summary = {k: v for k, v in tr.summary().items() if k != "wall_time_s"}
    frames = tr.online_frames()
    queries = [json.loads(x) for x in (run_dir / "queries.jsonl").read_text().splitlines()]
    attempts = [json.loads(x) for x in (run_dir / "attempts.jsonl").read_text().splitlines()]
    return {"summary": summary, "n": frames.shape[0], "pixels": frames.get("pixels").sum().item(),
            "episode": frames.get("episode").tolist(), "label": frames.get("label").tolist(),
            "queries": _strip(queries), "attempts": attempts}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    run_dir = tmp_path_factory.mktemp("ref")
    tr = toy_trainer(run_dir)
    tr.run()
    out = run_outputs(run_dir, tr)
    tr.close()
    assert out["summary"]["queries"] > 10 and out["summary"]["queries_failure"] > 0
    return out


class Crash(Exception):
    pass


def test_resume_after_crash_mid_stage_matches_uninterrupted(tmp_path, reference) -> None:
    run_dir = tmp_path / "run"
    steps = {"n": 0}

    def crash(trainer):
        steps["n"] += 1
        if steps["n"] == 97:
            raise Crash

    tr = toy_trainer(run_dir, crash)
    with pytest.raises(Crash):
        tr.run()
    tr.close()
    ck = load_checkpoint(run_dir)
    assert 0 < ck["counters"]["images"] < 97 + 1  # images = steps + the reset frame
    resumed = toy_trainer(run_dir)  # resume="auto" finds the checkpoint
    assert resumed.counters["images"] == ck["counters"]["images"]
    resumed.run()
    out = run_outputs(run_dir, resumed)
    resumed.close()
    assert out == reference


KILL_SCRIPT = textwrap.dedent("""
    import os, signal, sys
    sys.path.insert(0, {tests!r})
    import avid_rl
    from test_stagewise import toy_trainer
    from pathlib import Path
    n = [0]
    def kill(trainer):
        n[0] += 1
        if n[0] == {at}:
            os.kill(os.getpid(), signal.SIGKILL)
    toy_trainer(Path({run!r}), kill).run()
""")


@pytest.mark.parametrize("at", [71])
def test_resume_after_sigkill_matches_uninterrupted(tmp_path, reference, at) -> None:
    run_dir = tmp_path / "run"
    script = KILL_SCRIPT.format(tests=str(ROOT / "tests"), run=str(run_dir), at=at)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    # lines logged after the checkpoint exist on disk before the resume truncates them
    ck = load_checkpoint(run_dir)
    assert ck["counters"]["images"] < at + 1
    resumed = toy_trainer(run_dir)
    resumed.run()
    out = run_outputs(run_dir, resumed)
    resumed.close()
    assert out == reference


def test_fresh_start_clears_previous_run(tmp_path) -> None:
    tr, *_ = machine(tmp_path, level=0.9, answers=[])
    tr.run_attempt()
    tr.checkpoint()
    tr.close()
    again, *_ = machine(tmp_path, level=0.9, answers=[])  # auto: resumes
    assert again.counters["total_attempts"] == 1 and len(again) == 4
    again.close()
    world, model = make_toy()[0], CountingModel()
    fresh = StageWiseTrainer(world, model, FixedClassifiers(3, 0.9), LineSearchPlanner(model),
                             AnswerList([]), small_cfg(), tmp_path / "run", resume=False)
    assert fresh.counters["total_attempts"] == 0 and len(fresh) == 0
    assert not (tmp_path / "run" / "online_data").exists()
    fresh.close()
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        StageWiseTrainer(world, model, FixedClassifiers(3, 0.9), LineSearchPlanner(model),
                         AnswerList([]), small_cfg(), tmp_path / "other", resume=True)


def test_algorithm_config_from_yaml_and_validation() -> None:
    cfg = OmegaConf.merge({"seed": 5}, {"a": OmegaConf.load(ROOT / "conf/algorithm/avid.yaml")})
    algo = instantiate(cfg.a)
    assert isinstance(algo, AlgorithmConfig)
    assert algo.alpha == 0.8 and algo.K == 3 and algo.seed == 5 and algo.eval.trials == 10
    assert algo.retrain.every == 1 and algo.budget.images == 3000
    with pytest.raises(ValueError, match="alpha"):
        AlgorithmConfig(alpha=1.5)
    with pytest.raises(ValueError, match="K"):
        AlgorithmConfig(K=0)
    with pytest.raises(ValueError, match="explore_queries"):
        AlgorithmConfig(explore_steps=0, explore_queries=2)


def test_query_schedule() -> None:
    assert query_schedule(10, 3) == [3, 7, 10]
    assert query_schedule(3, 3) == [1, 2, 3]
    assert query_schedule(5, 0) == []
    with pytest.raises(ValueError):
        query_schedule(0, 2)


def test_explore_actions_hold_the_gripper_command_when_asked() -> None:
    """algorithm.explore_hold_grip: one gripper command (its sign opens or closes) for the
    whole EXPLORE segment, so a random close can grip; the arm's moves stay random, and
    the same draws are taken (a run without it is unchanged)."""
    import numpy as np

    from avid_rl.learning.explore import explore_actions

    free = explore_actions(np.random.default_rng(0), 50, 4, 0.5)
    held = explore_actions(np.random.default_rng(0), 50, 4, 0.5, hold_grip=True)
    assert torch.equal(free[:, :3], held[:, :3]) and free.abs().max() <= 0.5
    assert held[:, 3].eq(held[0, 3]).all() and held[0, 3] == free[0, 3]
    assert len(set(free[:, 3].sign().tolist())) == 2  # i.i.d.: the fingers flip
    assert explore_actions(np.random.default_rng(0), 0, 4, hold_grip=True).shape == (0, 4)


class PoolRecorder(FixedClassifiers):
    def fit(self, encode, negatives_pool: torch.Tensor, steps: int) -> None:
        super().fit(encode, negatives_pool, steps)
        self.pool = negatives_pool


@pytest.mark.parametrize("source", ["all", "pretraining"])
def test_retraining_pool_source(tmp_path, source: str) -> None:
    """retrain.pool_source: "all" teaches C that every online frame is a negative (the
    unqueried frames at the goal included); "pretraining" draws the pool from D only, so
    online frames are negatives only once labelled (line 14 of Algorithm 1)."""
    from tensordict import TensorDict

    world = make_toy()[0]
    n = 20
    initial = TensorDict({"pixels": torch.full((n, world.image_size, world.image_size, 3), 7,
                                               dtype=torch.uint8),
                          "action": torch.zeros(n, world.action_dim),
                          "episode": torch.zeros(n, dtype=torch.int64),
                          "step": torch.arange(n)}, batch_size=[n])
    clf = PoolRecorder(world.num_stages, 0.9)
    model = CountingModel()
    tr = StageWiseTrainer(world, model, clf, LineSearchPlanner(model),
                          AnswerList([False, False, False, False]),
                          small_cfg(retrain={"model_steps": 1, "classifier_steps": 1,
                                             "pool_source": source}),
                          tmp_path / "run", initial_data=initial)
    assert tr.run_attempt() == "failure" and clf.fits == 1
    trained_on = model.fit_sizes[0]  # D + the online frames so far
    assert trained_on > n
    if source == "all":
        assert len(clf.pool) == trained_on
    else:
        assert len(clf.pool) == n and bool((clf.pool == 7).all())
    tr.close()


class FramesRecorder(CountingModel):
    def fit(self, frames, steps: int) -> None:
        super().fit(frames, steps)
        self.frames = frames


def test_retraining_gives_the_model_the_robots_own_readings_and_no_other_state(tmp_path
                                                                              ) -> None:
    """A world model with a proprio term retrains on D ∪ online frames: both carry the
    robot's sensor readings, so they go along; the simulator's other state never does."""
    from tensordict import TensorDict

    world = make_toy()[0]
    toy_obs = world._obs

    def with_sensors():
        pixels, state = toy_obs()
        return pixels, {**state, "ee_pos": torch.zeros(3), "grip": torch.ones(1)}

    world._obs = with_sensors
    n = 20
    initial = TensorDict({"pixels": torch.zeros(n, world.image_size, world.image_size, 3,
                                                dtype=torch.uint8),
                          "action": torch.zeros(n, world.action_dim),
                          "episode": torch.zeros(n, dtype=torch.int64),
                          "step": torch.arange(n),
                          "state": TensorDict({"ee_pos": torch.zeros(n, 3),
                                               "grip": torch.zeros(n, 1),
                                               "cup_pos": torch.zeros(n, 3)}, [n])},
                         batch_size=[n])
    for data, has_sensors in ((initial, True), (initial.exclude("state"), False)):
        model = FramesRecorder()
        tr = StageWiseTrainer(world, model, FixedClassifiers(world.num_stages, 0.9),
                              LineSearchPlanner(model), AnswerList([False] * 4),
                              small_cfg(retrain={"model_steps": 1, "classifier_steps": 1}),
                              tmp_path / f"run{has_sensors}", initial_data=data)
        assert tr.run_attempt() == "failure"
        frames = model.frames
        assert frames.shape[0] > n
        if has_sensors:
            assert set(frames.get("state").keys()) == {"ee_pos", "grip"}  # no cup_pos
            assert bool((frames.get(("state", "grip"))[n:] == 1).all())  # online readings
        else:
            assert "state" not in frames.keys()
        tr.close()


class RestartRecorder(FixedClassifiers):
    def fit(self, encode, negatives_pool: torch.Tensor, steps: int,
            restart: bool = False) -> None:
        super().fit(encode, negatives_pool, steps)
        self.restarts = [*getattr(self, "restarts", []), restart]


@pytest.mark.parametrize("restart", [False, True])
def test_retraining_restarts_the_classifiers_when_asked(tmp_path, restart: bool) -> None:
    """retrain.classifier_restart: every retraining draws the heads afresh instead of
    fine-tuning the last ones; classifiers that cannot restart are refused up front."""
    world = make_toy()[0]
    cfg = small_cfg(retrain={"model_steps": 1, "classifier_steps": 1,
                             "classifier_restart": restart})
    clf = RestartRecorder(world.num_stages, 0.9)
    tr = StageWiseTrainer(world, CountingModel(), clf, LineSearchPlanner(CountingModel()),
                          AnswerList([False] * 4), cfg, tmp_path / "run")
    assert tr.run_attempt() == "failure" and clf.restarts == [restart]
    tr.close()
    if restart:
        with pytest.raises(ValueError, match="classifier_restart.*FixedClassifiers"):
            StageWiseTrainer(world, CountingModel(), FixedClassifiers(world.num_stages, 0.9),
                             LineSearchPlanner(CountingModel()), AnswerList([]), cfg,
                             tmp_path / "run2")


def test_bad_pool_source_is_refused() -> None:
    with pytest.raises(ValueError, match="pool_source"):
        small_cfg(retrain={"pool_source": "online"})


class TargetRecorder(FixedClassifiers):
    def __init__(self, num_stages: int, level: float) -> None:
        super().__init__(num_stages, level)
        self.added: list[tuple[int, int, list[float] | None]] = []

    def add_positives(self, stage: int, images: torch.Tensor, targets=None) -> None:
        self.added.append((stage, len(images),
                           None if targets is None else [round(float(t), 3) for t in targets]))


def test_hindsight_positives_label_the_approach_to_a_confirmed_goal(tmp_path) -> None:
    """algorithm.hindsight_positives: after a "yes", the robot's own frames just before the
    goal frame (this episode, planned towards this stage) are added as soft positives,
    the k-th one before with target decay**k; the paper's setting adds only the goal."""
    world = make_toy()[0]
    model = CountingModel()
    for w, expected in ((0, [(1, 1, None)]), (3, [(1, 1, None), (1, 3, [0.7, 0.49, 0.343])])):
        clf = TargetRecorder(world.num_stages, 0.9)
        tr = StageWiseTrainer(world, model, clf, LineSearchPlanner(model), AnswerList([True]),
                              small_cfg(hindsight_positives=w), tmp_path / f"run{w}")
        assert tr.run_attempt() == "success"
        assert clf.added == expected
        tr.close()
    with pytest.raises(ValueError, match="hindsight"):
        small_cfg(hindsight_decay=0.0)


class ForwardPlanner:
    """Ignores the reward: always full speed ahead (the frames differ; the test scripts C)."""

    def __init__(self, action_dim: int) -> None:
        self.action_dim = action_dim

    def reset(self) -> None:
        pass

    def plan(self, latent, reward_fn) -> torch.Tensor:
        return torch.ones(self.action_dim)


class ScriptedScores(FixedClassifiers):
    """C_goal of the frames the trainer scores, in order, from a list; records what it saw
    and what it was given as positives / negatives (as latents of the toy encoder)."""

    def __init__(self, num_stages: int, scores: list[float]) -> None:
        super().__init__(num_stages, 0.0)
        self.scores, self.seen, self.labelled = list(scores), [], []

    def prob(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        self.seen.append(float(latent.reshape(-1)[0]))
        return torch.tensor([self.scores.pop(0) if self.scores else 0.0])

    def add_positives(self, stage: int, images: torch.Tensor) -> None:
        self.labelled.append(("pos", stage, float(point_latent(images).reshape(-1)[0])))

    def add_negatives(self, stage: int, images: torch.Tensor) -> None:
        self.labelled.append(("neg", stage, float(point_latent(images).reshape(-1)[0])))


@pytest.mark.parametrize("answer", [True, False])
def test_query_peak_asks_about_the_attempts_best_frame_when_alpha_was_never_passed(
        tmp_path, answer: bool) -> None:
    """algorithm.query_peak_above: an attempt that stays under alpha shows the person its
    highest-C frame (if above the bar) and labels exactly that frame by the answer; the
    robot does not advance; the paper's setting (None) asks nothing."""
    world = make_toy()[0]
    # 4 planned-from frames and the last one; the peak (0.6) is the second frame
    scores = [0.2, 0.6, 0.3, 0.1, 0.2]
    for bar, asked in ((None, False), (0.65, False), (0.4, True)):
        clf = ScriptedScores(world.num_stages, scores)
        oracle = AnswerList([answer])
        tr = StageWiseTrainer(world, PointModel(), clf, ForwardPlanner(world.action_dim), oracle,
                              small_cfg(query_peak_above=bar, K=9), tmp_path / f"run{bar}{answer}")
        assert tr.run_attempt() == "none"
        assert tr.stage == 1
        if asked:
            assert oracle.asked[0][:2] == (1, "peak") and len(oracle.asked) == 1
            kind = "pos" if answer else "neg"
            assert len(set(clf.seen[:5])) == 5  # five different frames were scored
            assert clf.labelled == [(kind, 1, pytest.approx(clf.seen[1], abs=1e-6))]
            store = tr.goal_images if answer else tr.negative_images
            assert len(store[1]) == 1
        else:
            assert oracle.asked == [] and clf.labelled == []
        tr.close()
    with pytest.raises(ValueError, match="query_peak_above"):
        small_cfg(query_peak_above=0.9)  # alpha 0.8: above it the attempt asks anyway


class PlannerRewardWorld(PointWorld):
    """Writes the planner's reward into every observation, as AVID's TorchRL chain does
    (``ClassifierReward``: log C of the reward's head), here a low one (C = 0.05)."""

    def _obs(self):
        pixels, state = super()._obs()
        return pixels, {**state, keys.REWARD: torch.tensor([math.log(0.05)])}


def test_the_loop_tests_alpha_on_the_classifiers_score_not_on_the_planners_reward(
        tmp_path) -> None:
    """With success heads the planner's reward (the soft head, which soft approach labels
    keep under alpha at the goal) and the score alpha is tested on (the success head)
    differ. The loop's stop and question must read the latter, as the evaluation does:
    here the env's reward says 0.05 throughout, the classifiers' score 0.9 on frame 2."""
    world = PlannerRewardWorld()
    clf = ScriptedScores(world.num_stages, [0.2, 0.9, 0.3, 0.3, 0.3])
    oracle = AnswerList([True])
    tr = StageWiseTrainer(world, PointModel(), clf, ForwardPlanner(world.action_dim), oracle,
                          small_cfg(stop_on_threshold=True, K=9), tmp_path / "run")
    assert tr.run_attempt() == "success"
    assert oracle.asked[0][:2] == (1, "attempt") and tr.stage == 2
    assert attempt_log(tr)[0]["max_prob"] == pytest.approx(0.9)
    tr.close()


def test_an_attempt_that_stops_past_its_peak_asks_about_that_frame_below_alpha(
        tmp_path) -> None:
    """algorithm.stop_at=peak: the attempt stops on the first frame lower than the one
    before (here 0.6 after 0.9); that stop is the robot's "done", so the person is asked
    about that frame although it reads below alpha (0.8), and a "yes" moves on."""
    world = make_toy()[0]
    clf = ScriptedScores(world.num_stages, [0.2, 0.9, 0.6, 0.1, 0.1])
    oracle = AnswerList([True])
    tr = StageWiseTrainer(world, PointModel(), clf, ForwardPlanner(world.action_dim), oracle,
                          small_cfg(stop_on_threshold=True, stop_at="peak", K=9),
                          tmp_path / "run")
    assert tr.run_attempt() == "success"
    assert oracle.asked[0][:2] == (1, "attempt") and tr.stage == 2
    assert clf.labelled[0] == ("pos", 1, pytest.approx(clf.seen[2], abs=1e-6))  # the 0.6
    tr.close()


@pytest.mark.parametrize("still_there", [True, False])
def test_advance_on_peak_yes_asks_about_the_current_frame_and_moves_on_by_its_answer(
        tmp_path, still_there: bool) -> None:
    """algorithm.advance_on_peak_yes: after a "yes" at the peak the person is asked about
    the robot's current frame too; a "yes" there is a success (that frame a goal image,
    stage 2, no reset), a "no" labels that frame a negative and the reset runs."""
    world = make_toy()[0]
    clf = ScriptedScores(world.num_stages, [0.2, 0.6, 0.3, 0.1, 0.2])  # the peak: frame 2
    oracle = AnswerList([True, still_there])
    tr = StageWiseTrainer(world, PointModel(), clf, ForwardPlanner(world.action_dim), oracle,
                          small_cfg(query_peak_above=0.4, advance_on_peak_yes=True, K=9),
                          tmp_path / "run")
    outcome = tr.run_attempt()
    assert [q[:2] for q in oracle.asked] == [(1, "peak"), (1, "current")]
    last = clf.seen[4]  # the attempt's last frame: where the robot is when asked again
    assert last != pytest.approx(clf.seen[1], abs=1e-6)
    assert clf.labelled == [("pos", 1, pytest.approx(clf.seen[1], abs=1e-6)),
                            ("pos" if still_there else "neg", 1, pytest.approx(last, abs=1e-6))]
    stages = tr.online_frames().get("stage").tolist()
    if still_there:
        assert outcome == "success" and tr.stage == 2 and stages == [1] * 4
        assert len(tr.goal_images[1]) == 2
    else:
        assert outcome == "none" and tr.stage == 1 and stages == [1] * 4 + [0] * 4
        assert len(tr.negative_images[1]) == 1
    assert attempt_log(tr)[0]["outcome"] == outcome
    tr.close()
    with pytest.raises(ValueError, match="advance_on_peak_yes"):
        small_cfg(advance_on_peak_yes=True)  # no peak question to follow up
