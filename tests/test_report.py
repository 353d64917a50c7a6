"""Evaluation numbers (Wilson intervals, cumulative success), the Fig. 5 data, table and report."""

from __future__ import annotations

import csv
import json

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from avid_rl.learning.evaluate import (
    EvalResult,
    TrialResult,
    evaluate,
    evaluate_checkpoint,
    feedback_proportions,
    format_stage_ends,
    format_table,
    label_grid,
    plot_attempt_peaks,
    plot_feedback,
    plot_labels,
    plot_stage_ends,
    read_attempt_log,
    run_policy_trial,
    run_trial,
    stage_end_counts,
    wilson_interval,
    write_video,
)
from avid_rl.learning.oracles import SimOracle
from avid_rl.learning.report import write_report
from avid_rl.learning.stagewise import AlgorithmConfig, StageWiseTrainer
from avid_rl.testing.toy import make_toy


def test_wilson_interval_values() -> None:
    # reference values (Wilson score interval, z = 1.96)
    assert wilson_interval(8, 10) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(1, 1) == pytest.approx((0.2065, 1.0), abs=1e-4)
    with pytest.raises(ValueError, match="trials"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)


def _result(passed: list[int], S: int = 3) -> EvalResult:
    trials = [TrialResult(trial=i, seed=100 + i, stages_passed=p,
                          stage_ok=[s < p for s in range(S)], tries=[1] * max(1, p), steps=10,
                          unrecoverable=False, wall_s=0.1) for i, p in enumerate(passed)]
    succ = [sum(p >= s for p in passed) for s in range(1, S + 1)]
    return EvalResult(num_stages=S, trials=trials, successes=succ,
                      rates=[k / len(passed) for k in succ],
                      intervals=[wilson_interval(k, len(passed)) for k in succ], wall_s=1.0)


def test_table_layout() -> None:
    r = _result([3] * 8 + [1, 0])
    md = format_table({"AVID (ours)": r, "BC": _result([3] * 9 + [2])}, task="Coffee")
    lines = md.splitlines()
    assert lines[0] == "| Supervision | Method | Coffee stage 1 | Coffee stage 2 | Coffee stage 3 |"
    assert lines[2] == "| Human Demos | AVID (ours) | 90% [60, 98] | 80% [49, 94] | 80% [49, 94] |"
    assert lines[3].startswith("| Human Demos | BC | 100% [72, 100] | 100% [72, 100] | 90%")
    assert "10 trials" in md and "Wilson" in md
    with pytest.raises(ValueError):
        format_table({})


def test_feedback_proportions_and_plot(tmp_path) -> None:
    records = [{"attempt": 0, "kind": "attempt", "answer": False},
               {"attempt": 0, "kind": "explore", "answer": True},  # not an attempt
               {"attempt": 2, "kind": "attempt", "answer": True},
               {"attempt": 3, "kind": "attempt", "answer": True}]
    p = feedback_proportions(records, attempts=4, window=2)
    assert p["failure"].tolist() == [1.0, 0.5, 0.0, 0.0]
    assert p["none"].tolist() == [0.0, 0.5, 0.5, 0.0]
    assert p["success"].tolist() == [0.0, 0.0, 0.5, 1.0]
    q = feedback_proportions([], ["failure", "none", "success", "intervention"], window=10)
    assert q["none"].tolist() == pytest.approx([0, 0.5, 1 / 3, 0.5])
    # a peak question answers for its attempt where the attempt itself had no feedback
    peak = [{"attempt": 1, "kind": "peak", "answer": False},
            {"attempt": 2, "kind": "peak", "answer": True}]
    r = feedback_proportions(peak, ["success", "none", "failure"], window=1)
    assert r["failure"].tolist() == [0.0, 1.0, 1.0] and r["success"].tolist() == [1.0, 0, 0]
    png = plot_feedback(records, tmp_path / "fb.png", attempts=4)
    img = iio.imread(png)
    assert img.ndim == 3 and img.shape[0] > 100 and img.std() > 10


def test_attempt_peaks_plot_one_panel_per_stage(tmp_path) -> None:
    log = [{"stage": 1, "reverse": False, "outcome": "failure", "max_prob": 0.9},
           {"stage": 1, "reverse": False, "outcome": "intervention", "max_prob": float("nan")},
           {"stage": 1, "reverse": False, "outcome": "success", "max_prob": 0.95},
           {"stage": 1, "reverse": True, "outcome": "none", "max_prob": 0.2},
           {"stage": 2, "reverse": False, "outcome": "none", "max_prob": 0.1}]
    path = tmp_path / "attempts.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in log))
    assert [r["outcome"] for r in read_attempt_log(path)] == [r["outcome"] for r in log]
    assert read_attempt_log(tmp_path / "missing.jsonl") == []
    one = iio.imread(plot_attempt_peaks({"a": log}, tmp_path / "one.png", alpha=0.8))
    two = iio.imread(plot_attempt_peaks({"a": log[:3]}, tmp_path / "two.png", alpha=0.8))
    assert one.shape[0] > 1.5 * two.shape[0] and one.std() > 10  # a panel per stage
    with pytest.raises(ValueError, match="no forward attempts"):
        plot_attempt_peaks({"a": log[3:4]}, tmp_path / "none.png", alpha=0.8)


def test_attempt_peaks_plot_marks_the_answers_given_at_an_attempts_peak(tmp_path) -> None:
    """algorithm.query_peak_above asks about attempts whose C stayed below alpha: their
    answers are drawn on the attempts they belong to; a question about an attempt the log
    lacks draws nothing."""
    log = [{"attempt": i, "stage": 1, "reverse": False, "outcome": "none", "max_prob": p}
           for i, p in enumerate([0.2, 0.45, 0.1, 0.5])]
    asked = [{"kind": "peak", "stage": 1, "attempt": 1, "answer": True, "prob": 0.45},
             {"kind": "peak", "stage": 1, "attempt": 3, "answer": False, "prob": 0.5}]

    def draw(name: str, queries: list[dict]) -> np.ndarray:
        return iio.imread(plot_attempt_peaks({"a": log}, tmp_path / name, alpha=0.7,
                                             queries={"a": queries}))

    plain, marked = draw("plain.png", []), draw("marked.png", asked)
    assert plain.shape == marked.shape and not np.array_equal(plain, marked)
    elsewhere = [dict(asked[0], attempt=9)]
    assert np.array_equal(plain, draw("elsewhere.png", elsewhere))


def test_labels_picture_frames_each_answer_in_its_colour_one_panel_per_stage(
        tmp_path) -> None:
    yes = np.full((2, 8, 8, 3), 100, np.uint8)
    no = np.full((5, 8, 8, 3), 200, np.uint8)
    grid = label_grid(list(no), positive=False, columns=3, border=2)
    assert grid.shape == (2 * 12, 3 * 12, 3) and grid.dtype == np.uint8
    assert tuple(grid[0, 0]) == (198, 40, 40) and tuple(grid[6, 6]) == (200, 200, 200)
    assert (grid[12:, 24:] == 255).all()  # the sixth cell of two rows of three is blank
    assert tuple(label_grid(list(yes), positive=True)[0, 0]) == (46, 125, 50)
    both = iio.imread(plot_labels({1: torch.from_numpy(yes)}, {"1": no, 2: no[:1]},
                                  tmp_path / "both.png"))
    one = iio.imread(plot_labels({1: yes}, {}, tmp_path / "one.png"))
    assert both.shape[0] > one.shape[0]  # a second stage's panel, and the "no" rows
    with pytest.raises(ValueError, match="no labelled images"):
        plot_labels({1: []}, {}, tmp_path / "none.png")
    with pytest.raises(ValueError, match=r"\[H, W, 3\]"):
        label_grid([np.zeros((8, 8), np.uint8)], positive=True)


def test_write_video_gif_and_mp4(tmp_path) -> None:
    frames = [np.full((8, 8, 3), 30 * i, np.uint8) for i in range(5)]
    gif = write_video(frames, tmp_path / "v.gif", scale=4)
    assert iio.imread(gif, index=None).shape[:3] == (5, 32, 32)
    mp4 = write_video(frames, tmp_path / "v.mp4", scale=4)
    assert mp4.stat().st_size > 0
    with pytest.raises(ValueError, match="format"):
        write_video(frames, tmp_path / "v.avi")
    with pytest.raises(ValueError, match="no frames"):
        write_video([], tmp_path / "v.gif")


def test_run_trial_is_strict_and_cumulative() -> None:
    # stage 2's classifier is biased outside the true region and never corrected: the
    # classifier "succeeds" but the ground truth says no, so the trial stops at stage 1.
    world, model, clf, planner = make_toy(bias=(0.0, 0.09, 0.0))
    cfg = AlgorithmConfig(attempt_steps=15, progress=False)
    t = run_trial(world, model, clf, planner, cfg, seed=1, record=True)
    assert t.stages_passed == 1 and t.stage_ok == [True, False, False]
    assert len(t.frames) == t.steps + 1 and t.tries[0] == 1
    # the per-step trace: one row per step, the stop test's score, the in-order stage
    assert [r["step"] for r in t.trace] == list(range(1, t.steps + 1))
    assert [r["reached"] for r in t.trace] == sorted(r["reached"] for r in t.trace)
    assert t.trace[-1]["reached"] >= 1 and len(t.trace[-1]["predicates"]) == 3
    scores = [r["score"] for r in t.trace if r["score"] == r["score"]]  # NaN: not read
    assert len(scores) >= t.steps - 2 * sum(t.tries) and all(0 <= p <= 1 for p in scores)
    assert t.trace[-1]["score"] > cfg.alpha  # the reading that ended the last attempt
    world2, model2, clf2, planner2 = make_toy()
    t2 = run_trial(world2, model2, clf2, planner2, cfg, seed=1)
    assert t2.stages_passed == 3 and t2.stage_ok == [True, True, True]


class _ScriptedLab:
    """One stage, whose predicate holds from step ``holds_from`` on (and never before)."""

    num_stages, action_dim = 1, 2

    def __init__(self, holds_from: int) -> None:
        self.holds_from, self.t = holds_from, 0

    def _obs(self) -> tuple[torch.Tensor, dict]:
        return torch.zeros(3, 8, 8, dtype=torch.uint8), {
            "predicates": torch.tensor([self.t >= self.holds_from])}

    def reset(self, seed: int) -> tuple[torch.Tensor, dict]:
        self.t = 0
        return self._obs()

    def step(self, action: torch.Tensor, goal: int) -> tuple[torch.Tensor, dict]:
        self.t += 1
        return self._obs()


class _ScriptedScores:
    """A stage-aware policy that reads C_1 from a script (one value per frame scored)."""

    def __init__(self, scores: list[float]) -> None:
        self.scores = iter(scores)

    def reset(self) -> None:
        pass

    def prob(self, pixels, state, stage: int) -> float:
        return next(self.scores) if stage == 1 else 0.0

    def act(self, pixels, state, stage: int) -> torch.Tensor:
        return torch.zeros(2)


@pytest.mark.parametrize("stop_at, passed, ends", [
    ("peak", 1, [{"stopped, held": 1}]),        # the stop lands on the held frame (0.6)
    ("first", 0, [{"stopped, never reached": 1}])])  # the first frame above alpha: too early
def test_a_peak_stop_ends_the_stage_on_a_frame_that_reads_below_alpha(
        stop_at: str, passed: int, ends: list[dict]) -> None:
    """``peak`` stops on the first frame lower than the one before, which can read at or
    below alpha; the evaluator must take that as the policy's "done" (leave the stage,
    scored on that frame), not reset and try again as if C had never passed alpha."""
    cfg = AlgorithmConfig(attempt_steps=10, stop_at=stop_at, alpha=0.8, progress=False)
    policy = _ScriptedScores([0.1, 0.5, 0.9, 0.6] + [0.0] * 100)
    t = run_policy_trial(_ScriptedLab(holds_from=3), policy, cfg, seed=0)
    assert t.stages_passed == passed and t.tries == [1] and t.ends == ["stop"]
    assert t.steps == (3 if stop_at == "peak" else 2)
    counts = stage_end_counts([t], 1)
    assert {k: v for k, v in counts[0].items() if v} == ends[0]


def test_stage_ends_split_a_stages_failures_by_how_the_trial_left_it(tmp_path) -> None:
    """The report's table: per stage entered, a stop on the goal, a false stop, a grasp
    reached and lost, out of tries, unrecoverable; stages no trial entered are left out."""
    def trial(passed: int, first: list[int], ends: list[str]) -> TrialResult:
        return TrialResult(trial=0, seed=0, stages_passed=passed,
                           stage_ok=[i < passed for i in range(3)], tries=[1] * len(ends),
                           steps=9, unrecoverable=ends[-1] == "unrecoverable", wall_s=0.0,
                           first_step=first, ends=ends)

    trials = [trial(1, [4, -1, -1], ["stop", "stop"]),          # stage 2: a false stop
              trial(0, [5, -1, -1], ["tries"]),                 # reached, lost, out of tries
              trial(0, [-1, -1, -1], ["unrecoverable"]),
              trial(0, [-1, -1, -1], ["stop"])]                 # stage 1: a false stop
    counts = stage_end_counts(trials, 3)
    assert counts[0]["stopped, held"] == 1 and counts[0]["stopped, never reached"] == 1
    assert counts[0]["out of tries, reached but lost"] == 1 and counts[0]["unrecoverable"] == 1
    assert counts[1]["stopped, never reached"] == 1 and sum(counts[1].values()) == 1
    assert sum(counts[2].values()) == 0
    result = EvalResult(num_stages=3, trials=trials, successes=[1, 0, 0],
                        rates=[0.25, 0, 0], intervals=[(0, 1)] * 3, wall_s=0.0)
    md = format_stage_ends(result)
    assert "| stage 1 | stage 2 |" in md and "stage 3" not in md
    assert "| stopped, never reached | 1 | 1 |" in md
    one = iio.imread(plot_stage_ends({"": counts}, tmp_path / "one.png"))
    two = iio.imread(plot_stage_ends({"a": counts, "b": stage_end_counts(trials[3:], 3)},
                                     tmp_path / "two.png"))
    assert two.shape[0] > one.shape[0] and one.std() > 10  # two stages, two bars a panel
    with pytest.raises(ValueError, match="entered a stage"):
        plot_stage_ends({"a": stage_end_counts([], 3)}, tmp_path / "none.png")
    no_stages = [TrialResult(trial=0, seed=0, stages_passed=1, stage_ok=[True], tries=[],
                             steps=3, unrecoverable=False, wall_s=0.0, first_step=[2])]
    assert format_stage_ends(EvalResult(num_stages=1, trials=no_stages, successes=[1],
                                        rates=[1.0], intervals=[(0, 1)], wall_s=0.0)) == ""


def test_a_trial_is_a_function_of_its_seed_not_of_the_trials_before_it() -> None:
    # a sampling planner (latent CEM) over the toy: trial seed 7 run alone, after trial 5,
    # and after a global-RNG draw must roll out the same steps with the same scores, so two
    # evaluations of one checkpoint that differ in anything else are paired trial by trial
    from avid_rl.planners import LatentCEM
    from avid_rl.runs.components import LatentPlanner

    world, model, clf, _ = make_toy(bias=(0.0, 0.06, 0.0))
    cfg = AlgorithmConfig(attempt_steps=15, progress=False)

    def planner() -> LatentPlanner:
        return LatentPlanner(LatentCEM(model, None, action_dim=world.action_dim, horizon=4,
                                       num_candidates=16, num_elites=4, iterations=2,
                                       fused=False, seed=3))

    def rollout(t) -> tuple:
        return t.steps, t.tries, t.first_step, [r["score"] for r in t.trace]

    alone = run_trial(world, model, clf, planner(), cfg, seed=7, record=True)
    shared = planner()
    run_trial(world, model, clf, shared, cfg, seed=5)
    torch.rand(3)
    after = run_trial(world, model, clf, shared, cfg, seed=7, record=True)
    assert rollout(after) == rollout(alone)
    other = run_trial(world, model, clf, planner(), cfg, seed=8, record=True)
    assert rollout(other) != rollout(alone)  # the seed does reach the planner's draws


def test_train_evaluate_report_end_to_end(tmp_path) -> None:
    world, model, clf, planner = make_toy(bias=(0.0, 0.06, 0.0))
    cfg = AlgorithmConfig(attempt_steps=15, explore_steps=6, explore_queries=3, progress=False,
                          budget={"passes": 6, "images": 2000},
                          eval={"trials": 4, "videos": 2, "seed": 500})
    run = tmp_path / "run"
    tr = StageWiseTrainer(world, model, clf, planner, SimOracle(), cfg, run / "train")
    summary = tr.run()
    tr.close()
    res = evaluate(world, model, clf, planner, cfg, run / "eval", training=summary,
                   run_dir=run / "train")
    assert res.rates == [1.0, 1.0, 1.0] and len(res.trials) == 4
    rows = list(csv.DictReader((run / "eval" / "trials.csv").open()))
    assert [r["seed"] for r in rows] == ["500", "501", "502", "503"]
    assert rows[0]["stages_passed"] == "3" and rows[0]["stage3"] == "1"
    assert {"video_0", "video_1", "trace_0", "feedback_png", "queries_csv",
            "attempt_peaks_png", "labels_png"} <= set(res.files)
    trace = list(csv.DictReader((run / "eval" / "trial_00_trace.csv").open()))
    assert trace[0]["step"] == "1" and trace[-1]["reached"] == "3"
    saved = json.loads((run / "eval" / "eval.json").read_text())
    assert saved["successes"] == [4, 4, 4] and saved["training"]["queries"] == summary["queries"]
    report = write_report(run, res, task="toy", config={"alpha": cfg.alpha})
    text = report.read_text()
    assert report == run / "report.md"
    assert "| Human Demos | AVID (ours) | 100% [51, 100]" in text
    assert f"| feedback queries (key presses) | {summary['queries']} (success " in text
    assert "](eval/feedback.png)" in text and "](eval/trial_00.gif)" in text
    assert "](eval/attempt_peaks.png)" in text and "](eval/labels.png)" in text
    assert f"| online images | {summary['online_images']} |" in text
    for link in ("eval/feedback.png", "eval/attempt_peaks.png", "eval/labels.png",
                 "eval/trial_01.gif", "eval/trials.csv"):
        assert (run / link).is_file()

    # eval-only from the checkpoint, into fresh (untrained) components
    world3, model3, clf3, planner3 = make_toy(bias=(0.0, 0.06, 0.0))
    before = clf3.prob(torch.tensor([[0.55]]), 2).item()
    again = evaluate_checkpoint(run / "train", world3, model3, clf3, planner3, cfg,
                                out_dir=tmp_path / "eval_only")
    assert clf3.prob(torch.tensor([[0.55]]), 2).item() != before  # trained labels loaded
    assert again.rates == res.rates
    assert again.training["online_images"] == summary["online_images"]
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        evaluate_checkpoint(tmp_path / "missing", world3, model3, clf3, planner3, cfg)


def _write_trials(path, rows) -> None:
    """A trials.csv with the evaluator's columns, rows as (seed, stages_passed, steps)."""
    path.mkdir(parents=True, exist_ok=True)
    with (path / "trials.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["trial", "seed", "stages_passed", "stage1", "stage2", "steps"])
        for i, (seed, passed, steps) in enumerate(rows):
            w.writerow([i, seed, passed, int(passed >= 1), int(passed >= 2), steps])


def test_compare_evaluations_pairs_trials_on_shared_seeds(tmp_path) -> None:
    from avid_rl.learning.compare import compare_evaluations, format_comparison, mcnemar_exact

    assert mcnemar_exact(0, 0) == 1.0 and mcnemar_exact(0, 9) == pytest.approx(2 / 2**9)
    assert mcnemar_exact(3, 3) == 1.0 and mcnemar_exact(5, 1) == mcnemar_exact(1, 5)
    _write_trials(tmp_path / "a", [(10, 1, 20), (11, 2, 40), (12, 0, 9), (13, 1, 30)])
    _write_trials(tmp_path / "b", [(11, 1, 35), (12, 0, 9), (13, 2, 50), (14, 2, 50)])
    c = compare_evaluations(tmp_path / "a", tmp_path / "b" / "trials.csv")
    assert c.seeds == 3 and c.identical == 1  # seeds 11-13; only 12 rolled out the same
    s1, s2 = c.stages
    assert (s1.both, s1.only_a, s1.only_b, s1.neither) == (2, 0, 0, 1)
    assert (s2.both, s2.only_a, s2.only_b, s2.neither) == (0, 1, 1, 1) and s2.p_value == 1.0
    assert "| 2 | 1 | 1 | 0 | 1 | 1 | 1 |" in format_comparison(c)
    with pytest.raises(FileNotFoundError, match="trials.csv"):
        compare_evaluations(tmp_path / "a", tmp_path / "missing")
    _write_trials(tmp_path / "c", [(99, 1, 5)])
    with pytest.raises(ValueError, match="share no trial seed"):
        compare_evaluations(tmp_path / "a", tmp_path / "c")
