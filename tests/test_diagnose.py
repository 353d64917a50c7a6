"""``avid-rl job=diagnose``: the diagnostic ladder at the smoke preset, and its bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from avid_rl import config_dir
from avid_rl.diagnostics.ladder import RUNGS, drop_verdict
from avid_rl.jobs import run_job


def ladder_cfg(tmp: Path, *overrides: str):
    with initialize_config_dir(config_dir(), version_base="1.3"):
        return compose("config", overrides=["preset=smoke", "job=diagnose",
                                            f"cache_dir={tmp / 'cache'}",
                                            f"run_dir={tmp / 'run'}", *overrides])


def test_smoke_ladder_writes_table_csv_and_plot(tmp_path: Path) -> None:
    out = run_job(ladder_cfg(tmp_path))
    run = tmp_path / "run"
    assert Path(out["report"]) == run / "ladder.md"
    md = (run / "ladder.md").read_text()
    for title in ("true simulator", "privileged classifiers", "translator=oracle", "4. AVID"):
        assert title in md
    assert "open-loop latent error" in md and "key presses" in md
    with (run / "ladder.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["rung"] for r in rows] == [r for r in RUNGS for _ in range(3)]
    assert {r["trials"] for r in rows} == {"2"}
    for r in rows:
        assert 0.0 <= float(r["wilson_lo"]) <= float(r["rate"]) <= float(r["wilson_hi"]) <= 1
    assert (run / "ladder.png").stat().st_size > 1000
    js = json.loads((run / "ladder.json").read_text())
    assert js[0]["explain"]["plans"] > 0  # rung 1 really planned in the simulator
    assert set(js[1]["explain"]["world_model"]) >= {"rel_err_1", "latent_variance"}
    for rung in RUNGS:  # each rung scored by the one evaluator: its trials.csv is there
        assert (run / rung / ("eval" if rung in ("oracle_translation", "avid") else ".")
                / "trials.csv").is_file()


@pytest.mark.parametrize("override, match", [
    ("diagnose.rungs=[sim_planning,teleport]", "teleport"),
    ("diagnose.trials=0", "diagnose.trials"),
    ("diagnose.privileged_positives=[robot_dreams]", "privileged_positives"),
    ("diagnose.privileged_positives=[]", "privileged_positives"),
    ("diagnose.start=on_the_moon", "diagnose.start"),
    ("diagnose.start=gripper_around_cup", "privileged rungs only"),
    ("diagnose.imagined_labels=-1", "diagnose.imagined_labels"),
    ("diagnose.imagined_labels=two", "diagnose.imagined_labels"),
    ("diagnose.refine=-1", "diagnose.refine"),
    ("diagnose.refine_trials=0", "diagnose.refine_trials"),
    ("diagnose.refine=1 diagnose.guard=1.0", "diagnose.guard wraps"),
])
def test_bad_ladder_config_fails_before_writing(tmp_path: Path, override: str,
                                                match: str) -> None:
    with pytest.raises(ValueError, match=match):
        run_job(ladder_cfg(tmp_path, *override.split()))
    assert not (tmp_path / "run").exists() and not (tmp_path / "cache").exists()


def test_from_run_without_components_fails_before_writing(tmp_path: Path) -> None:
    empty = tmp_path / "not_a_run"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="no trained components"):
        run_job(ladder_cfg(tmp_path, f"diagnose.from_run={empty}"))
    assert not (tmp_path / "run").exists() and not (tmp_path / "cache").exists()


def test_verdict_names_the_rung_where_success_drops() -> None:
    rows = [{"rung": "sim_planning", "rates": [0.9]}, {"rung": "privileged_reward",
                                                       "rates": [0.8]},
            {"rung": "oracle_translation", "rates": [0.1]}, {"rung": "avid", "rates": [0.0]}]
    assert "'privileged_reward'" in drop_verdict(rows) and "'oracle_translation'" in \
        drop_verdict(rows)
    assert "top rung" in drop_verdict([{"rung": "sim_planning", "rates": [0.0]}])
    # a ladder that starts lower down blames nothing it did not run
    alone = drop_verdict([{"rung": "avid", "rates": [0.0]}])
    assert "planner settings" not in alone and f"diagnose.rungs=[{','.join(RUNGS)}]" in alone


def test_privileged_approach_labels_mark_the_steps_before_each_onset_in_its_episode():
    """Rung 2's soft approach labels: scale * decay**k on the k = 1..window frames before
    each stage onset of the same episode, 0 elsewhere (and all 0 at window 0, the paper)."""
    import torch
    from tensordict import TensorDict

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import approach_labels

    episode = torch.tensor([0] * 6 + [1] * 4)
    step = torch.tensor([0, 1, 2, 3, 4, 5, 0, 1, 2, 3])
    marks = torch.full((10,), -1)
    marks[0], marks[4], marks[6], marks[7] = 0, 1, 0, 1  # stage 1 at step 4 and at step 1
    frames = TensorDict({keys.EPISODE: episode, keys.STEP: step, keys.INSTRUCTION: marks},
                        batch_size=[10])
    labels = approach_labels(frames, num_stages=2, window=2, decay=0.5, scale=0.8)
    assert labels.shape == (10, 3)
    expected = torch.zeros(10)
    expected[3], expected[2], expected[6] = 0.8 * 0.5, 0.8 * 0.25, 0.8 * 0.5
    assert torch.allclose(labels[:, 1], expected)  # never across episodes, never the onset
    assert not labels[:, [0, 2]].any()
    assert not approach_labels(frames, 2, window=0, decay=0.5).any()


def test_privileged_positives_leave_out_the_done_frames_of_a_dataset_not_named(tmp_path):
    """A dataset left out of ``diagnose.privileged_positives`` gives rung 2 no positives,
    and its done frames are no negatives either; its other frames stay negatives."""
    import torch
    from tensordict import TensorDict

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import POSITIVE_OK, privileged_classifiers

    cfg = ladder_cfg(tmp_path)
    size, n = int(cfg.env.image_size), 8
    predicates = torch.zeros(n, int(cfg.task.num_stages), dtype=torch.bool)
    predicates[:4, 0] = True  # frames 0-3: stage 1 holds; 0-1 from a dataset left out
    ok = torch.tensor([False, False, True, True, True, True, False, False])
    frames = TensorDict({keys.PIXELS: torch.randint(0, 255, (n, size, size, 3),
                                                    dtype=torch.uint8),
                         keys.STATE: TensorDict({"predicates": predicates}, [n]),
                         POSITIVE_OK: ok}, [n])
    dim = int(cfg.world_model.build.latent_dim)

    def encode(pixels):
        return pixels.float().flatten(1)[:, :dim] / 255.0

    clf = privileged_classifiers(cfg, frames, encode)
    assert len(clf.positives[1]) == 2  # frames 2-3 only
    assert len(clf.negatives[1]) == 4  # frames 4-7: never the left-out done frames 0-1


def test_diagnose_start_moves_where_the_privileged_rungs_start(tmp_path):
    """``diagnose.start`` names the setting each try of rungs 1-2 starts from: with coffee's
    ``gripper_around_cup`` the open fingers start at the standing cup."""
    from avid_rl.diagnostics.ladder import _eval_env
    from avid_rl.sim.props import CUP_GRASP_HEIGHT

    cfg = ladder_cfg(tmp_path, "task=coffee", "diagnose.start=gripper_around_cup",
                     "diagnose.rungs=[privileged_reward]")
    env = _eval_env(cfg, str(cfg.diagnose.start))
    env.reset()
    task, physics = env.env.composer_env.task, env.env.composer_env.physics
    tcp, cup = task.embodiment.ee_pos(physics), task.cup.bottom_pos(physics)
    assert abs(tcp[0] - cup[0]) < 0.02 and abs(tcp[1] - cup[1]) < 0.02
    assert abs(tcp[2] - cup[2] - CUP_GRASP_HEIGHT) < 0.03


@pytest.mark.parametrize("overrides, match", [
    (["diagnose.waypoint=teleport"], "diagnose.waypoint='teleport'"),
    (["task=cup_retrieval", "diagnose.waypoint=at_cup"], "not of task 'cup_retrieval'"),
    (["diagnose.rungs=[sim_planning]", "diagnose.waypoint=at_cup"], "add privileged_reward"),
    (["diagnose.waypoint=at_cup", "diagnose.waypoint_weight=1.5"], "waypoint_weight=1.5"),
    (["diagnose.waypoint=at_cup", "diagnose.waypoint_alpha=0"], "waypoint_alpha=0"),
    (["diagnose.waypoint=[above_cup,teleport]"], r"\['teleport'\] unknown"),
    (["diagnose.waypoint=[at_cup,at_cup]"], "names a waypoint twice"),
    (["diagnose.waypoint=[above_cup,at_cup]", "diagnose.waypoint_weight=0.1"],
     "planned in legs only"),
    (["diagnose.waypoint=at_cup", "diagnose.waypoint_frames=-5"], "waypoint_frames=-5"),
    (["diagnose.waypoint_frames=100"], "name a waypoint"),
    (["diagnose.waypoint=at_cup", "diagnose.waypoint_refine=-1"], "waypoint_refine=-1"),
    (["diagnose.waypoint=at_cup", "diagnose.waypoint_refine=11"], "waypoint_refine=11"),
    (["diagnose.waypoint=at_cup", "diagnose.waypoint_refine=1",
      "diagnose.waypoint_refine_trials=0"], "waypoint_refine_trials=0"),
    (["diagnose.waypoint=at_cup", "diagnose.waypoint_refine=2",
      "diagnose.waypoint_weight=0.5"], "drop one of them"),
    (["diagnose.waypoint_refine=2"], "name a waypoint"),
    (["diagnose.waypoint=at_cup", "diagnose.waypoint_radius=0.2"], "waypoint_radius=0.2"),
    (["diagnose.waypoint=at_cup", "diagnose.waypoint_radius=wide"], "waypoint_radius='wide'"),
    (["diagnose.waypoint_radius=0.04"], "name a waypoint"),
    (["diagnose.waypoint=over_slot", "diagnose.waypoint_frames=100"], "drop one of them"),
    (["diagnose.waypoint=[at_cup,over_slot]"], "lead to different ones"),
    (["diagnose.guard=0"], "diagnose.guard=0"),
    (["diagnose.guard=yes"], "diagnose.guard='yes'"),
    (["diagnose.rungs=[sim_planning]", "diagnose.guard=1.0"], "add privileged_reward"),
])
def test_bad_waypoint_fails_before_writing(tmp_path: Path, overrides, match) -> None:
    with pytest.raises(ValueError, match=match):
        run_job(ladder_cfg(tmp_path, *overrides))
    assert not (tmp_path / "run").exists() and not (tmp_path / "cache").exists()


def _cup_state(ee, cup=(0.0, 0.0, 0.0), upright=1.0, grasped=0.0, grip=None):
    import torch

    state = {"ee_pos": torch.tensor(ee), "cup_pos": torch.tensor(cup),
             "cup_upright": torch.tensor([upright]), "cup_grasped": torch.tensor([grasped])}
    if grip is not None:
        state["grip"] = torch.tensor([grip])
    return state


def test_waypoint_labels_hold_for_open_fingers_around_the_standing_cup_only():
    import torch
    from tensordict import TensorDict

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import waypoint_labels

    states = [_cup_state([0.01, 0.0, 0.05]),            # around the cup: holds
              _cup_state([0.01, 0.0, 0.05], grasped=1.0),  # holding it: the stage, not this
              _cup_state([0.05, 0.0, 0.05]),            # 5 cm off its axis
              _cup_state([0.0, 0.0, 0.12]),             # above its rim
              _cup_state([0.0, 0.0, 0.05], upright=0.5)]   # the cup toppled
    frames = TensorDict({keys.STATE: TensorDict(
        {k: torch.stack([s[k] for s in states]) for k in states[0]}, [5])}, [5])
    assert waypoint_labels(frames, "at_cup").tolist() == [True, False, False, False, False]
    # above_cup: over the standing cup's axis, the tcp 11-17 cm up (the pads over its rim)
    assert waypoint_labels(frames, "above_cup").tolist() == [False, False, False, True, False]
    with pytest.raises(ValueError, match="unknown waypoint"):
        waypoint_labels(frames, "teleport")
    # a wider window (diagnose.waypoint_radius, for a gripper that clears the cup by more)
    # takes in the tcp 5 cm off the axis, and nothing that is not at the standing cup
    assert waypoint_labels(frames, "at_cup", 0.055).tolist() == [True, False, True, False,
                                                                 False]


def test_over_slot_holds_for_a_held_cup_just_over_the_slot_only():
    """diagnose.waypoint=over_slot (before coffee's stage 2): the cup in the fingers, its
    axis within the window of the slot's, its bottom 0.5-6 cm over the tray."""
    import torch
    from tensordict import TensorDict

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import waypoint_labels

    slot = torch.tensor([0.2, 0.1, 0.05])
    cups = [([0.21, 0.1, 0.08], 1.0),   # held, 1 cm off, 3 cm up: holds
            ([0.21, 0.1, 0.08], 0.0),   # the same place, not held
            ([0.25, 0.1, 0.08], 1.0),   # 5 cm off the slot's axis
            ([0.2, 0.1, 0.15], 1.0),    # 10 cm up
            ([0.2, 0.1, 0.05], 1.0)]    # down on the tray: the stage's own moment
    st = {"cup_pos": torch.tensor([c for c, _ in cups]),
          "cup_grasped": torch.tensor([[g] for _, g in cups]),
          "slot_pos": slot.expand(len(cups), 3)}
    frames = TensorDict({keys.STATE: TensorDict(st, [len(cups)])}, [len(cups)])
    assert waypoint_labels(frames, "over_slot").tolist() == [True, False, False, False, False]
    assert waypoint_labels(frames, "over_slot", 0.06).tolist()[2]  # a wider window


def test_waypoint_radius_is_the_labs_clearance_unless_set(tmp_path):
    from avid_rl.diagnostics.ladder import waypoint_radius
    from avid_rl.sim.tasks.reach import AT_CUP_RADIUS

    assert waypoint_radius(ladder_cfg(tmp_path, "diagnose.waypoint=at_cup")) == AT_CUP_RADIUS
    wide = ladder_cfg(tmp_path, "diagnose.waypoint=at_cup", "diagnose.waypoint_radius=0.04")
    assert waypoint_radius(wide) == 0.04


def test_placed_frames_put_half_the_open_fingers_in_a_waypoints_window(tmp_path):
    """``diagnose.waypoint_frames``' probe set: uint8 frames of the task's camera with the
    standing cup, every other one inside a named waypoint's window (taken in turn)."""
    import torch

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import waypoint_labels
    from avid_rl.diagnostics.placed import near_cup_frames

    cfg = ladder_cfg(tmp_path, "task=coffee")
    frames = near_cup_frames(cfg, 24, 90_000, ["above_cup", "at_cup"])
    size = int(cfg.env.image_size)
    assert frames.get(keys.PIXELS).shape == (24, size, size, 3)
    assert frames.get(keys.PIXELS).dtype == torch.uint8
    st = frames.get(keys.STATE)
    assert bool((st.get("cup_upright") > 0.99).all()) and not bool(st.get("cup_grasped").any())
    above, at = waypoint_labels(frames, "above_cup"), waypoint_labels(frames, "at_cup")
    assert above[0::4].float().mean() >= 0.8 and at[2::4].float().mean() >= 0.8  # IK's slack
    assert not bool((above & at).any())
    with pytest.raises(ValueError, match="n >= 1"):
        near_cup_frames(cfg, 0, 90_000, ["at_cup"])


def test_rung_two_plans_via_a_waypoint_with_placed_frames(tmp_path):
    """A smoke rung 2 through a chain of waypoints whose classifiers take placed frames:
    the ladder reports each waypoint's passes and the placed frames."""
    out = run_job(ladder_cfg(tmp_path, "task=coffee", "diagnose.rungs=[privileged_reward]",
                             "diagnose.trials=2", "diagnose.waypoint=[above_cup,at_cup]",
                             "diagnose.waypoint_frames=40"))
    md = Path(out["report"]).read_text()
    assert "above_cup -> at_cup" in md and "with 40 frames placed near the cup" in md
    rung = [r for r in json.loads((tmp_path / "run" / "ladder.json").read_text())
            if r["rung"] == "privileged_reward"][0]
    counts = rung["explain"]["waypoint"]["counts"]
    assert counts["segments"] >= 2 and set(counts["passed"]) == {"above_cup", "at_cup"}


def test_rung_two_refines_the_waypoint_on_the_planners_passes(tmp_path):
    """``diagnose.waypoint_refine=R``: R rounds of trials on seeds of their own, each
    mining the frames where the waypoint's classifier passed; the ladder reports per round
    how many passes the simulator confirmed."""
    out = run_job(ladder_cfg(tmp_path, "task=coffee", "diagnose.rungs=[privileged_reward]",
                             "diagnose.trials=1", "diagnose.waypoint=at_cup",
                             "diagnose.waypoint_alpha=0.05", "diagnose.waypoint_refine=2",
                             "diagnose.waypoint_refine_trials=1"))
    md = Path(out["report"]).read_text()
    assert "refined on the planner's passes (round 1: " in md and "round 2: " in md
    rung = [r for r in json.loads((tmp_path / "run" / "ladder.json").read_text())
            if r["rung"] == "privileged_reward"][0]
    refined = rung["explain"]["waypoint"]["refined"]
    assert [h["round"] for h in refined] == [1, 2]
    assert all(0 <= h["truly"] <= h["passes"] for h in refined)
    assert refined[0]["passes"] > 0  # at a C of 0.05 the smoke lab's planner passes it
    # the evaluation's counts start after the refinement
    assert rung["explain"]["waypoint"]["counts"]["segments"] >= 1


def test_waypoint_policy_keeps_a_copy_of_each_pass_frame_when_asked():
    import torch

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import WaypointStagePolicy

    policy = WaypointStagePolicy(None, _Scores(1.0, []), _Planner(), 4,
                                 {"at_cup": _Scores(-1.0, [0.1, 0.9])}, stage=1, alpha=0.8)
    policy.pass_frames = []
    state = {**_cup_state([0.0, 0.0, 0.05]), keys.LATENT: torch.zeros(1, 3)}
    pixels = torch.full((8, 8, 3), 7, dtype=torch.uint8)
    policy.reset()
    policy.act(pixels, state, 1)  # C 0.1: no pass
    policy.act(pixels, state, 1)  # C 0.9: the pass
    pixels.zero_()
    state["ee_pos"][0] = 1.0  # the env moves on: the recorded frame does not
    assert len(policy.pass_frames) == 1
    px, st = policy.pass_frames[0]
    assert int(px.min()) == 7 and float(st["ee_pos"][0]) == 0.0
    assert set(st) == {"ee_pos", "cup_pos", "cup_upright", "cup_grasped"}


class _Scores:
    """A stand-in classifier: C is the given values in turn; log C a tag naming it."""

    def __init__(self, tag: float, probs: list[float]) -> None:
        self.tag, self.probs = tag, list(probs)

    def prob(self, latent, stage):
        import torch

        return torch.tensor([self.probs.pop(0)])

    def log_prob(self, latent, stage):
        import torch

        return torch.full(latent.shape[:-1], self.tag)


class _Planner:
    """A stand-in planner: records the reward of the latent it is asked to plan from."""

    def __init__(self) -> None:
        self.rewards: list[float] = []
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def plan(self, latent, reward):
        import torch

        self.rewards.append(float(reward(torch.zeros(1, 3))[0]))
        return torch.zeros(4)


class _Fixed:
    """A stand-in classifier with the same C everywhere."""

    def __init__(self, p: float) -> None:
        self.p = p

    def prob(self, latent, stage):
        import torch

        return torch.tensor([self.p])

    def log_prob(self, latent, stage):
        import math

        import torch

        return torch.full(latent.shape[:-1], math.log(self.p))


def test_waypoint_policy_plans_to_the_waypoint_first_then_to_the_stage():
    """Each segment towards the waypoint's stage plans on log C_waypoint until C_waypoint
    > α, then on the stage's own C for the rest of the segment; other stages never see it."""
    import torch

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import WaypointStagePolicy

    planner = _Planner()
    policy = WaypointStagePolicy(None, _Scores(1.0, []), planner, 4,
                                 {"at_cup": _Scores(-1.0, [0.1, 0.5, 0.9, 0.2])}, stage=1,
                                 alpha=0.8)
    state = {**_cup_state([0.0, 0.0, 0.05]), keys.LATENT: torch.zeros(1, 3)}
    pixels = torch.zeros(8, 8, 3, dtype=torch.uint8)
    policy.reset()
    for _ in range(4):
        policy.act(pixels, state, 1)
    assert planner.rewards == [-1.0, -1.0, 1.0, 1.0]  # two steps to the waypoint, then C_1
    policy.reset()
    policy.act(pixels, state, 2)  # another stage: its own C at once
    policy.reset()
    policy.act(pixels, state, 1)  # a new segment towards stage 1: the waypoint again
    assert planner.rewards[4:] == [1.0, -1.0]
    assert policy.counts == {"segments": 2, "passed": {"at_cup": 1},
                             "passed_truly": {"at_cup": 1}}
    assert planner.resets == 4  # every segment, and once more on passing the waypoint


def test_a_chain_of_waypoints_is_passed_in_order_then_the_stage():
    """``diagnose.waypoint=[above_cup,at_cup]``: each segment plans on the first waypoint
    until it passes, then on the second, then on the stage's C; passing two in one step
    goes straight to the next goal, and only true passes count as truly there."""
    import torch

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import WaypointStagePolicy

    planner = _Planner()
    above, at = _Scores(-2.0, [0.1, 0.9, 0.9]), _Scores(-1.0, [0.3, 0.95, 0.9])
    policy = WaypointStagePolicy(None, _Scores(1.0, []), planner, 4,
                                 {"above_cup": above, "at_cup": at}, stage=1, alpha=0.8)
    state = {**_cup_state([0.0, 0.0, 0.14]), keys.LATENT: torch.zeros(1, 3)}  # over the rim
    pixels = torch.zeros(8, 8, 3, dtype=torch.uint8)
    policy.reset()
    for _ in range(3):
        policy.act(pixels, state, 1)
    assert planner.rewards == [-2.0, -1.0, 1.0]  # above_cup, at_cup, then C_1
    policy.reset()
    policy.act(pixels, state, 1)  # a new segment: both pass at once, so C_1 straight away
    assert planner.rewards[3:] == [1.0]
    assert policy.counts == {"segments": 2, "passed": {"above_cup": 2, "at_cup": 2},
                             "passed_truly": {"above_cup": 2, "at_cup": 0}}


def test_waypoint_weight_makes_one_reward_and_leaves_the_stop_test_the_stages():
    """``waypoint_weight=w``: the planner's reward for the stage is log(C_stage + w
    C_waypoint), every other stage's is its own log C, and C > α still reads C_stage."""
    import math

    import torch

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import WaypointStagePolicy

    planner = _Planner()
    policy = WaypointStagePolicy(None, _Fixed(0.01), planner, 4, {"at_cup": _Fixed(0.5)},
                                 stage=1, alpha=0.8, weight=0.1)
    state = {**_cup_state([0.0, 0.0, 0.05]), keys.LATENT: torch.zeros(1, 3)}
    pixels = torch.zeros(8, 8, 3, dtype=torch.uint8)
    policy.reset()
    policy.act(pixels, state, 1)
    policy.act(pixels, state, 2)
    assert planner.rewards == pytest.approx([math.log(0.01 + 0.1 * 0.5), math.log(0.01)])
    assert policy.prob(pixels, state, 1) == pytest.approx(0.01)  # the stage's own C


def test_guard_adds_log_c_up_to_every_planning_reward_and_leaves_the_stop_test():
    """``diagnose.guard=w``: every head's planning reward is log C + w log C_up, through
    the waypoint legs too, and C > α (stop and pass tests) still reads the classifier's own."""
    import math

    import torch

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import Guarded, WaypointStagePolicy

    up = _Fixed(0.25)
    planner = _Planner()
    policy = WaypointStagePolicy(None, Guarded(_Fixed(0.01), up, 2.0), planner, 4,
                                 {"at_cup": Guarded(_Fixed(0.5), up, 2.0)}, stage=1, alpha=0.8)
    state = {**_cup_state([0.0, 0.0, 0.05]), keys.LATENT: torch.zeros(1, 3)}
    pixels = torch.zeros(8, 8, 3, dtype=torch.uint8)
    policy.reset()
    policy.act(pixels, state, 1)  # the waypoint's leg (its C 0.5 <= α)
    policy.act(pixels, state, 2)
    guard = 2.0 * math.log(0.25)
    assert planner.rewards == pytest.approx([math.log(0.5) + guard, math.log(0.01) + guard])
    assert policy.prob(pixels, state, 1) == pytest.approx(0.01)


def test_rung_two_with_the_guard_reports_how_it_reads_a_fallen_cup(tmp_path):
    out = run_job(ladder_cfg(tmp_path, "task=coffee", "diagnose.rungs=[privileged_reward]",
                             "diagnose.trials=1", "diagnose.guard=0.5"))
    assert "+ 0.5 log C_up" in Path(out["report"]).read_text()
    rung = [r for r in json.loads((tmp_path / "run" / "ladder.json").read_text())
            if r["rung"] == "privileged_reward"][0]
    guard = rung["explain"]["guard"]
    assert guard["weight"] == 0.5 and 0.0 <= guard["false_alarms"] <= 1.0
    # the smoke lab's few held-out episodes may hold no fallen cup: then no share, not NaN
    assert (guard["fallen_caught"] is None) == (guard["fallen_frames"] == 0)


def test_imagined_latents_roll_out_the_recorded_actions_within_an_episode_only():
    """diagnose.imagined_labels: the latent imagined j steps on from frame i is labelled by
    frame i + j of the same episode, and no rollout crosses into the next episode."""
    import torch
    from tensordict import TensorDict

    from avid_rl import keys
    from avid_rl.diagnostics.ladder import imagined_latents

    class Shift(torch.nn.Module):  # z' = z + a[0]: the latent counts the steps taken
        def transition(self, z, a):
            return z + a[:, :1]

    n_ep, length = 2, 5
    steps = torch.arange(length).repeat(n_ep)
    done = (steps >= 3).reshape(-1, 1).expand(-1, 3).clone()  # every stage done from step 3
    frames = TensorDict({
        keys.PIXELS: steps.reshape(-1, 1, 1, 1).expand(-1, 4, 4, 3).to(torch.uint8),
        keys.ACTION: torch.ones(n_ep * length, 4),
        keys.STEP: steps,
        keys.EPISODE: torch.arange(n_ep).repeat_interleave(length),
        keys.STATE: TensorDict({"predicates": done}, [n_ep * length])}, [n_ep * length])
    z, labels, ok = imagined_latents(Shift(), frames, lambda p: p[:, 0, 0, :1].float(), 2,
                                     torch.Generator().manual_seed(0))
    assert len(z) == n_ep * ((length - 1) + (length - 2))  # none across the boundary
    predicted_step = z[:, 0]  # = the step of the frame each imagined latent predicts
    assert torch.equal(labels[:, 1], predicted_step >= 3) and bool(ok.all())
    assert bool((predicted_step >= 1).all()) and bool((predicted_step < length).all())


def test_rung_two_trains_its_classifiers_on_imagined_latents_when_asked(tmp_path):
    out = run_job(ladder_cfg(tmp_path, "task=coffee", "diagnose.rungs=[privileged_reward]",
                             "diagnose.trials=1", "diagnose.imagined_labels=2"))
    report = Path(out["report"]).read_text()
    assert "trained also on their 2-step imagined latents" in report
    assert "imagined latents, 1-" in report  # read on imagined latents whether or not trained
    rung = [r for r in json.loads((tmp_path / "run" / "ladder.json").read_text())
            if r["rung"] == "privileged_reward"][0]
    assert rung["explain"]["imagined_labels"] == 2
    assert len(rung["explain"]["held_out_imagined_pr"]) == 3


def test_rung_two_refines_its_stage_classifiers_on_the_planners_passes(tmp_path):
    """diagnose.refine: Algorithm 1's refinement with the simulator as the oracle; each pass
    of a C_stage is labelled by the predicate and the classifiers are refit on them."""
    out = run_job(ladder_cfg(tmp_path, "task=coffee", "diagnose.rungs=[privileged_reward]",
                             "diagnose.trials=1", "diagnose.refine=2",
                             "diagnose.refine_trials=1"))
    rung = [r for r in json.loads((tmp_path / "run" / "ladder.json").read_text())
            if r["rung"] == "privileged_reward"][0]
    rounds = rung["explain"]["refine"]
    assert [r["round"] for r in rounds] == [1, 2]
    assert all(0 <= r["truly"] <= r["passes"] for r in rounds)
    for r in rounds:  # the per-stage counts add up to the round's
        assert sum(n for n, _ in r["by_stage"].values()) == r["passes"]
        assert sum(t for _, t in r["by_stage"].values()) == r["truly"]
    assert "refined on the planner's passes" in Path(out["report"]).read_text()


def test_pass_recorder_labels_each_pass_by_the_stages_predicate():
    import torch

    from avid_rl.diagnostics.ladder import PassRecorder

    class Scored(_StillPolicy):
        def prob(self, pixels, state, stage):
            return 0.9 if stage == 2 else 0.1

    rec = PassRecorder(Scored(), alpha=0.8)
    frame = torch.zeros(4, 4, 3, dtype=torch.uint8)
    for predicates in ([True, False, False], [True, True, False]):
        for stage in (1, 2):
            rec.prob(frame, {"predicates": torch.tensor(predicates)}, stage)
    assert [(s, held) for s, _, held in rec.passes] == [(2, False), (2, True)]


class _StillPolicy:
    """A rung-2 policy that never moves and scores every frame 0 (ClosestToCup's tests)."""

    def reset(self) -> None:
        pass

    def reseed(self, seed: int) -> None:
        pass

    def prob(self, pixels, state, stage):
        return 0.0

    def act(self, pixels, state, stage):
        import torch

        return torch.zeros(4)


def test_closest_to_cup_records_each_trials_nearest_approach_during_stage_one():

    from avid_rl.diagnostics.ladder import ClosestToCup
    from avid_rl.sim.props import CUP_GRASP_HEIGHT

    tracked = ClosestToCup(_StillPolicy())
    g = CUP_GRASP_HEIGHT
    for trial in ([(0.3, 1), (0.1, 1), (0.0, 2)], [(0.05, 1)]):
        tracked.reseed(0)
        for dz, stage in trial:  # stage 2's steps do not count
            tracked.act(None, _cup_state([0.0, 0.0, g + dz]), stage)
    assert tracked.closest == pytest.approx([0.1, 0.05])
    assert "median 0.075 m" in tracked.summary() and "in 0 of 2" in tracked.summary()


def test_closest_to_cup_records_the_cup_at_c1s_first_pass_of_alpha():
    import torch

    from avid_rl.diagnostics.ladder import ClosestToCup

    class Scripted:  # C_1 reads the frame's "score"
        def reset(self) -> None:
            pass

        def reseed(self, seed: int) -> None:
            pass

        def prob(self, pixels, state, stage):
            return float(state["score"])

        def act(self, pixels, state, stage):
            return torch.zeros(4)

    def frame(score, done=0.0, grasped=0.0):
        return {**_cup_state([0.0, 0.0, 0.1], grasped=grasped), "score": score,
                "predicates": torch.tensor([done, 0.0, 0.0])}

    tracked = ClosestToCup(Scripted(), alpha=0.8)
    trials = ([frame(0.3), frame(0.9, grasped=1.0), frame(0.95, done=1.0)],  # held, too early
              [frame(0.9, done=1.0, grasped=1.0)],                            # done
              [frame(0.5), frame(0.85)],                                      # free
              [frame(0.2)],                                                   # never
              [frame(0.99)])                                                  # stage 2 only
    for i, trial in enumerate(trials):
        tracked.reseed(i)
        for f in trial:
            tracked.prob(None, f, 2 if i == 4 else 1)
    assert tracked.first_stops == ["held", "done", "free", None, None]
    assert ("C_1 first passes α in 3 of 5 trials: stage 1 done 1, the cup in the pads but "
            "not yet lifted 1, not held 1") in tracked.summary()


def test_knock_causes_read_what_the_fingers_did_as_the_cup_began_to_fall():
    from avid_rl.diagnostics.ladder import ClosestToCup, knock_text
    from avid_rl.sim.props import CUP_GRASP_HEIGHT

    g = CUP_GRASP_HEIGHT
    tilted = 0.8  # past 15 deg
    trials = {
        # came down 3 cm onto the cup's rim, 2.5 cm off its axis: the cup tilts
        "down": [([0.025, 0, g + 0.06], 1.0, 0), ([0.025, 0, g + 0.03], 1.0, 0),
                 ([0.025, 0, g + 0.02], tilted, 0)],
        # held, then the cup tilts out of the pads, the grip shut (closure 0.55 -> 0.6)
        "dropped": [([0, 0, g], 1.0, 1), ([0, 0, g + 0.02], 1.0, 1), ([0, 0, g + 0.03], tilted, 0)],
        # held, then the fingers open (closure 0.55 -> 0.3) and the cup tilts out
        "let go": [([0, 0, g], 1.0, 1), ([0, 0, g + 0.02], 1.0, 1), ([0, 0, g + 0.03], tilted, 0)],
        # swept along x into the cup's side
        "sideways": [([-0.08, 0, g], 1.0, 0), ([-0.04, 0, g], 1.0, 0), ([-0.01, 0, g], tilted, 0)],
        "not knocked": [([0, 0, g + 0.1], 1.0, 0)],
    }
    closures = {"dropped": [0.55, 0.55, 0.6], "let go": [0.55, 0.55, 0.3]}
    tracked = ClosestToCup(_StillPolicy())
    for i, (name, steps) in enumerate(trials.items()):
        tracked.reseed(i)
        for k, (ee, up, held) in enumerate(steps):
            grip = closures[name][k] if name in closures else None
            tracked.act(None, _cup_state(ee, upright=up, grasped=held, grip=grip), 1)
    causes = tracked.knock_causes([True, True, True, True, False])
    assert [c and c["cause"] for c in causes] == ["down", "dropped", "dropped", "sideways", None]
    # whether the fingers opened is read from the closure only where the state has it
    assert [c and c["released"] for c in causes] == [None, False, True, None, None]
    assert causes[0]["tcp_over_grasp_m"] == pytest.approx(0.03)
    assert causes[0]["tcp_from_axis_m"] == pytest.approx(0.025)
    assert causes[3]["tcp_from_axis_xy_m"] == pytest.approx([-0.04, 0.0])
    text = knock_text(causes)
    assert text.startswith("knocked over in 4 of 5 trials") and "down 1 (tcp +3.0 cm" in text
    assert "dropped 2 (" in text and "the fingers opened in 1)" in text
    assert ("sideways 1 (tcp +0.0 cm over the grasp point, 4.0 cm from the axis: |x| 4.0, "
            "|y| 0.0)") in text
    assert knock_text([None, None]) == "no cup knocked over"
