"""Contracts of the simulated lab (avid_rl.sim): builds, observations, predicates, demos."""

from __future__ import annotations

import numpy as np
import pytest

from avid_rl.sim import TASK_NAMES, make_composer_env, settings_for
from avid_rl.sim.arena import project_points
from avid_rl.sim.embodiments import HAND_GEOMS
from avid_rl.sim.paired import render_paired
from avid_rl.sim.props import cup_outline
from avid_rl.sim.sawyer import FINGER_WIDTH
from avid_rl.sim.scripted import ScriptedController, run_demo

COMBOS = [(t, e) for t in TASK_NAMES for e in ("robot", "human")]
_ENVS: dict = {}


def env_for(task: str, embodiment: str, **kwargs):
    """One cached env per configuration (building costs ~0.5 s)."""
    key = (task, embodiment, tuple(sorted(kwargs.items())))
    if key not in _ENVS:
        _ENVS[key] = make_composer_env(task, embodiment, random_state=0, **kwargs)
    return _ENVS[key]


@pytest.mark.parametrize("task,embodiment", COMBOS)
def test_env_builds_and_observes(task, embodiment):
    env = env_for(task, embodiment)
    ts = env.reset()
    pixels = ts.observation["pixels"]
    assert pixels.dtype == np.uint8 and pixels.shape == (64, 64, 3)
    assert pixels.std() > 10, "the frame should show a scene, not a flat colour"
    spec = env.action_spec()
    assert spec.shape == (4,) and np.all(spec.minimum == -1) and np.all(spec.maximum == 1)
    preds = env.task.stage_predicates(env.physics)
    assert preds.dtype == np.bool_ and preds.shape == (env.task.num_stages,)
    assert env.task.num_stages == {"coffee": 3, "cup_retrieval": 5, "reach": 2}[task]
    state = env.task.privileged_state(env.physics)
    assert {k: v.shape for k, v in state.items()} == env.task.privileged_spec()
    assert all(v.dtype == np.float32 for v in state.values())
    ts = env.step(np.array([0.5, -0.5, 0.2, 1.0], np.float32))
    assert ts.observation["pixels"].shape == (64, 64, 3)
    assert not env.task.unrecoverable(env.physics)


@pytest.mark.parametrize("embodiment", ["robot", "human"])
def test_same_seed_same_pixels(embodiment):
    actions = np.random.RandomState(1).uniform(-1, 1, (8, 4)).astype(np.float32)
    runs = []
    for _ in range(2):
        env = make_composer_env("coffee", embodiment, random_state=7)
        frames = [env.reset().observation["pixels"]]
        frames += [env.step(a).observation["pixels"] for a in actions]
        runs.append(np.stack(frames))
    np.testing.assert_array_equal(runs[0], runs[1])
    other = make_composer_env("coffee", embodiment, random_state=8).reset()
    assert not np.array_equal(other.observation["pixels"], runs[0][0])


@pytest.mark.parametrize("task,embodiment", COMBOS)
def test_scripted_demo_completes_all_stages(task, embodiment):
    env = env_for(task, embodiment)
    ctrl = ScriptedController(task, embodiment, rng=3, noise=0.1)
    _, actions, stages = run_demo(env, ctrl, max_steps=150)
    assert stages[-1] == env.task.num_stages, f"stopped at stage {stages[-1]} ({ctrl.waypoint})"
    assert np.all(np.diff(stages) >= 0)
    assert actions.dtype == np.float32 and np.all(np.abs(actions) <= 1)


def test_gripper_lifted_needs_the_drawer_still_open():
    """Stage 3 of cup retrieval is the arm up and out of the way of an open drawer: an arm
    up over a drawer it pushed shut has not done it."""
    env = make_composer_env("cup_retrieval", "robot", setting="drawer_open", random_state=0)
    env.reset()
    assert env.task.stage_predicates(env.physics)[1:3].tolist() == [True, True]
    env.task.cabinet.set_drawer_open(env.physics, 0.05)
    env.physics.forward()
    assert env.task.stage_predicates(env.physics)[1:3].tolist() == [False, False]


def test_set_offset_moves_one_waypoint_and_refuses_what_is_not_in_the_plan():
    """A probe's grasp beside the handle: the fingers close where the offset says."""
    env = env_for("cup_retrieval", "robot")
    ts = env.reset()
    ctrl = ScriptedController("cup_retrieval", "robot", rng=0, noise=0.0)
    ctrl.reset(env)
    with pytest.raises(ValueError, match="no waypoint 'at the handle'"):
        ctrl.set_offset("at the handle", [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="offset must be 3 finite numbers"):
        ctrl.set_offset("at handle", [0.03, 0.0])
    offset = np.array([0.03, 0.0, 0.0])
    ctrl.set_offset("at handle", offset)
    for _ in range(60):
        if ctrl.waypoint == "grasp handle":
            break
        ts = env.step(ctrl.act(ts))
    assert ctrl.waypoint == "grasp handle"
    state = env.task.privileged_state(env.physics)
    assert np.linalg.norm(state["ee_pos"] - (state["handle_pos"] + offset)) < 0.012
    assert np.linalg.norm(state["ee_pos"] - state["handle_pos"]) > 0.02


def test_start_at_carries_a_held_cup_into_the_slot():
    """From the cup already in the gripper, the plan from its lift on puts it in the slot
    (stage 2) without the approach and grasp before it (the stage-2 plans' benchmark)."""
    env = env_for("coffee", "robot", setting="cup_in_gripper")
    ts = env.reset()
    ctrl = ScriptedController("coffee", "robot", rng=0, noise=0.1)
    ctrl.reset(env)
    with pytest.raises(ValueError, match="no waypoint 'carry'"):
        ctrl.start_at("carry")
    ctrl.start_at("lift")
    assert ctrl.waypoint == "lift"
    for _ in range(60):
        if ctrl.waypoint == "out of slot":
            break
        ts = env.step(ctrl.act(ts))
    assert ctrl.waypoint == "out of slot"
    assert env.task.stage_predicates(env.physics)[1], "the cup should stand in the slot"


def test_handle_grasp_between_refuses_a_hook_and_keeps_the_demo_grasp():
    """Closed fingers pressed on top of the bar count as stage 1 under ``contact`` but not
    under ``between``; the scripted grasp (the bar between the pads) passes both."""
    with pytest.raises(ValueError, match="handle_grasp must be one of"):
        make_composer_env("cup_retrieval", "robot", random_state=0, handle_grasp="hook")
    env = env_for("cup_retrieval", "robot", handle_grasp="between")
    emb = env.task.embodiment
    env.reset()
    for _ in range(60):  # closed fingers driven onto the bar's top
        state = env.task.privileged_state(env.physics)
        goal = state["handle_pos"] + np.array([0.0, 0.0, 0.025])
        env.step(np.append(np.clip(8 * (goal - state["ee_pos"]), -1, 1), 1.0).astype(np.float32))
    assert emb.grip(env.physics) > 0.95
    assert emb.holding_handle(env.physics) and not emb.holding_handle(env.physics, True)
    assert not env.task.stage_predicates(env.physics)[0]
    _, _, stages = run_demo(env, ScriptedController("cup_retrieval", "robot", rng=0), 150)
    assert stages[-1] == env.task.num_stages


def test_handle_rgba_colours_the_bar_in_the_frame_and_refuses_a_bad_colour():
    """``task.sim.handle_rgba`` paints the graspable bar (what the camera shows at the bar's
    projection changes to that colour) in both embodiments' labs; a bad value is named."""
    with pytest.raises(ValueError, match="handle_rgba must be 3 or 4 numbers"):
        make_composer_env("cup_retrieval", "robot", random_state=0, handle_rgba=[0, 2, 0])
    for embodiment in ("robot", "human"):
        frames = {}
        for name, rgba in (("metal", None), ("green", [0.1, 0.8, 0.2])):
            env = make_composer_env("cup_retrieval", embodiment, random_state=0,
                                    handle_rgba=rgba)
            pixels = env.reset().observation["pixels"].astype(float)
            handle = env.task.privileged_state(env.physics)["handle_pos"]
            u, v = project_points(env.physics, env.task.root_entity.camera,
                                  handle[None] + [[0, 0, -0.01]], 64)[0].astype(int)
            frames[name] = pixels[v, u]
        green, metal = frames["green"], frames["metal"]
        assert green[1] - green[0] > 60 and abs(metal[1] - metal[0]) < 30, (green, metal)


def test_pressed_final_stage_robot():
    env = env_for("coffee", "robot", final_stage="pressed")
    _, _, stages = run_demo(env, ScriptedController("coffee", "robot", rng=0), 150)
    assert stages[-1] == 3
    assert env.task.privileged_state(env.physics)["button_pos"][0] >= env.task.press_depth


def test_lift_height_asks_for_a_higher_lift():
    """``lift_height`` moves "cup picked up" to a cup held that far above the table: the
    scripted demo still finishes, and its stage-1 onset comes later, with the cup higher."""
    onsets, heights = {}, {}
    for lift in (0.04, 0.08):
        env = make_composer_env("coffee", "robot", random_state=0, lift_height=lift)
        controller = ScriptedController("coffee", "robot", rng=0)
        ts = env.reset()
        controller.reset(env)
        for t in range(1, 151):
            ts = env.step(controller.act(ts))
            if lift not in onsets and env.task.stage >= 1:
                onsets[lift] = t
                heights[lift] = float(env.task.privileged_state(env.physics)["cup_pos"][2])
            if env.task.stage == 3 and controller.done:
                break
        assert env.task.stage == 3, lift
        assert heights[lift] >= lift
    assert onsets[0.08] > onsets[0.04] and heights[0.08] > heights[0.04] + 0.02


@pytest.mark.parametrize("width", [None, 0.05, 0.1])
def test_finger_open_widens_the_open_grip_and_still_grasps(width):
    """``finger_open`` moves the open fingers' inner faces that far from the centre line
    (the clearance around the cup), ``finger_width`` makes each pad that wide across the
    grip (how far off its axis the cup is still held), the grip still reads 0 open and 1
    closed, and the scripted demo still picks the cup up with the wider gripper."""
    grip = {} if width is None else {"finger_width": width}
    env = make_composer_env("coffee", "robot", random_state=0, finger_open=0.065, **grip)
    controller = ScriptedController("coffee", "robot", rng=0)
    ts = env.reset()
    arm = env.task.embodiment.arm
    assert arm.finger_opening(env.physics) == pytest.approx(0.065, abs=1e-3)
    for side in ("left", "right"):
        pad = env.physics.named.model.geom_size[f"sawyer/finger_{side}_pad"]
        assert 2 * pad[1] == pytest.approx(width or FINGER_WIDTH)
    assert arm.grip_closure(env.physics) == pytest.approx(0.0, abs=1e-3)
    controller.reset(env)
    for _ in range(150):
        ts = env.step(controller.act(ts))
        if env.task.stage >= 1:
            break
    assert env.task.stage >= 1 and env.task.embodiment.holding_cup(env.physics)


@pytest.mark.parametrize("table_friction,toppled", [(None, True), (0.4, False)])
def test_a_smoother_table_slides_the_pushed_cup_instead_of_toppling_it(
        monkeypatch, table_friction, toppled):
    """The open fingers pushed along x at full speed into the standing cup, 4 cm over the
    grasp height: on the lab's table (the cup's friction, 1.2) the cup topples; with
    ``table_friction=0.4`` it slides along, upright."""
    from avid_rl.sim.props import CUP_GRASP_HEIGHT
    from avid_rl.sim.tasks import UPRIGHT_COS, coffee

    monkeypatch.setattr(coffee.CoffeeTask, "_around_cup_start", staticmethod(
        lambda xy, _rs: np.array([xy[0] - 0.12, xy[1], CUP_GRASP_HEIGHT + 0.04])))
    env = make_composer_env("coffee", "robot", setting="gripper_around_cup", random_state=0,
                            table_friction=table_friction)
    env.reset()
    table = env.physics.named.model
    assert table.geom_priority["table"] == (0 if table_friction is None else 1)
    x0 = env.task.cup.bottom_pos(env.physics)[0]
    for _ in range(6):
        env.step(np.array([1.0, 0.0, 0.0, -1.0], np.float32))
    assert (env.task.cup.axis_up(env.physics) < UPRIGHT_COS) == toppled
    if not toppled:
        assert env.task.cup.bottom_pos(env.physics)[0] > x0 + 0.03  # pushed along


@pytest.mark.parametrize("task", TASK_NAMES)
def test_settings_reset_cleanly(task):
    env = env_for(task, "robot")
    for setting in settings_for(task):
        env = make_composer_env(task, "robot", setting=setting, random_state=2)
        env.reset()
        assert not env.task.unrecoverable(env.physics), setting
        env.step(np.zeros(4, np.float32) + np.array([0, 0, 0, 1], np.float32))
        state = env.task.privileged_state(env.physics)
        if setting == "cup_in_gripper":
            assert state["cup_grasped"][0] == 1.0
            assert env.task.stage_predicates(env.physics)[3 if task == "cup_retrieval" else 0]
        if setting == "cup_over_slot":  # held just over the machine's slot, not yet in it
            slot = env.task.machine.slot_pos(env.physics)
            assert state["cup_grasped"][0] == 1.0
            assert np.all(np.abs(state["cup_pos"][:2] - slot[:2]) <= 0.041)
            assert 0.0 < state["cup_pos"][2] - slot[2] <= 0.065
            assert not env.task.stage_predicates(env.physics)[1]
        if setting == "empty_at_slot":  # the open fingers there, the cup on the table
            slot = env.task.machine.slot_pos(env.physics)
            assert state["cup_grasped"][0] == 0.0 and state["cup_pos"][2] < 0.01
            assert np.all(np.abs(state["ee_pos"][:2] - slot[:2]) <= 0.041)
            assert np.linalg.norm(state["cup_pos"][:2] - slot[:2]) > 0.1



def test_cup_spread_narrows_where_the_cup_starts():
    """cup_spread scales the range the "default" setting places the cup over, about its
    centre; 0 puts it at the centre on every seed."""
    from avid_rl.sim.tasks.coffee import CoffeeTask

    centre = np.array([0.5 * (lo + hi) for lo, hi in CoffeeTask.CUP_RANGE])
    for spread, task in ((0.0, "coffee"), (0.3, "reach")):
        env = make_composer_env(task, "robot", cup_spread=spread, random_state=3)
        for _ in range(3):
            env.reset()
            xy = env.task.cup.bottom_pos(env.physics)[:2]
            width = np.array([hi - lo for lo, hi in CoffeeTask.CUP_RANGE])
            assert np.all(np.abs(xy - centre) <= 0.5 * spread * width + 0.005), (spread, xy)

def test_unrecoverable_when_cup_topples():
    env = env_for("coffee", "robot")
    env.reset()
    half = np.sqrt(0.5)
    env.task.cup.set_cup_pose(env.physics, [0.0, -0.1, 0.03], [half, half, 0.0, 0.0])
    env.physics.forward()
    assert env.task.unrecoverable(env.physics)


def test_human_look_varies_per_episode():
    env = env_for("coffee", "human")
    geom = env.physics.model.name2id("human/palm", "geom")
    colours = []
    for _ in range(3):
        env.reset()
        colours.append(env.physics.model.geom_rgba[geom].copy())
    assert not np.allclose(colours[0], colours[1]) or not np.allclose(colours[1], colours[2])


def test_image_size_is_configurable():
    env = make_composer_env("cup_retrieval", "robot", image_size=32, random_state=0)
    assert env.reset().observation["pixels"].shape == (32, 32, 3)


def test_paired_render_puts_gripper_at_hand():
    human = env_for("cup_retrieval", "human")
    robot = make_composer_env("cup_retrieval", "robot", random_state=5)
    robot.reset()
    ts = human.reset()
    ctrl = ScriptedController("cup_retrieval", "human", rng=0)
    ctrl.reset(human)
    for _ in range(25):
        ts = human.step(ctrl.act(ts))
    image = render_paired(robot, human)
    assert image.dtype == np.uint8 and image.shape == (64, 64, 3)
    hand = human.task.embodiment.ee_pos(human.physics)
    np.testing.assert_allclose(robot.task.embodiment.ee_pos(robot.physics), hand, atol=0.01)
    np.testing.assert_allclose(robot.task.cabinet.drawer_open(robot.physics),
                               human.task.cabinet.drawer_open(human.physics), atol=1e-6)


@pytest.mark.parametrize("kwargs,match", [
    ({"task": "tea"}, "unknown task 'tea'.*coffee, cup_retrieval"),
    ({"embodiment": "dog"}, "unknown embodiment 'dog'"),
    ({"setting": "cup_on_moon"}, "unknown setting .*cup_on_moon.*default"),
    ({"image_size": 0}, "image_size"),
    ({"workspace_low": (0.1, 0, 0), "workspace_high": (0.0, 1, 1)}, "workspace_low must be <"),
    ({"workspace_low": (np.nan, 0, 0)}, "finite"),
    ({"workspace_low": (0, 0)}, "3 numbers"),
    ({"final_stage": "sideways"}, "unknown final_stage"),
    ({"cup_spread": 1.5}, "cup_spread"),
    ({"lift_height": 0.0}, "lift_height"),
    ({"finger_open": 0.2}, "finger_open must be in"),
    ({"finger_width": 0.12}, "finger_width must be in"),
    ({"table_friction": 0.0}, "table_friction must be in"),
    ({"table_friction": "abc"}, "table_friction must be a number, got 'abc'"),
    ({"finger_width": "wide"}, "finger_width must be a number"),
    ({"control_timestep": 0.052}, "multiple of physics_timestep"),
    ({"embodiment": "human", "skin_range": (0.8, 0.2)}, "skin_range"),
])
def test_bad_inputs_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_composer_env(**kwargs)


def test_settings_for_and_bad_task():
    assert settings_for("coffee")[0] == "default" and "cup_in_machine" in settings_for("coffee")
    assert "drawer_open" in settings_for("cup_retrieval")
    with pytest.raises(ValueError, match="unknown task"):
        settings_for("nope")
    with pytest.raises(ValueError, match="drawer_open_distance"):
        make_composer_env("cup_retrieval", drawer_open_distance=0.5)
    with pytest.raises(ValueError, match="embodiment"):
        ScriptedController("coffee", "robot").reset(env_for("coffee", "human"))


def test_pixels_rendered_once_per_control_step():
    env = make_composer_env("coffee", "robot", random_state=0)
    calls = []
    render = env.task.camera.render

    def counting(physics):
        calls.append(1)
        return render(physics)

    env.task.camera.render = counting
    env.reset()
    after_reset = len(calls)
    for _ in range(3):
        env.step(np.zeros(4, np.float32))
    assert len(calls) - after_reset == 3, f"{len(calls) - after_reset} renders for 3 steps"


# --- camera framing -------------------------------------------------------------------
# Smallest projected cup width (px at 64x64) over the reset states of every setting; the
# old shared camera gave 3.6-4.2 px. 8 px does not fit with the props where they are: the
# tightest framing that keeps every predicate object in view gives about 5.4 / 6.2 px
# (docs/sim.md "Camera framing").
MIN_CUP_PX = {"coffee": 5.2, "cup_retrieval": 6.0, "reach": 5.2}  # reach: coffee's scene



def _predicate_points(env, embodiment: str) -> dict[str, np.ndarray]:
    physics, task = env.physics, env.task
    hand = [physics.data.geom_xpos[physics.model.name2id(n, "geom")]
            for n in HAND_GEOMS[embodiment]]
    points = {"cup": cup_outline(physics),
              "gripper/hand": np.stack([task.embodiment.ee_pos(physics), *hand])}
    if task.machine is not None:
        points["button"] = task.machine.button_top(physics)[None]
        points["slot"] = task.machine.slot_pos(physics)[None]
    if task.cabinet is not None:
        points["handle"] = task.cabinet.handle_pos(physics)[None]
        points["cabinet top"] = task.cabinet.top_pos(physics)[None]
    return points


@pytest.mark.parametrize("task,embodiment", COMBOS)
def test_camera_frames_every_predicate_object(task, embodiment):
    size = 64
    for setting in settings_for(task):
        env = make_composer_env(task, embodiment, setting=setting, random_state=11)
        camera = env.task.root_entity.camera
        for _ in range(3):
            env.reset()
            points = _predicate_points(env, embodiment)
            for name, pts in points.items():
                uv = project_points(env.physics, camera, pts, size)
                assert np.all((uv >= 0) & (uv <= size)), (
                    f"{setting}: {name} projects outside the {size}x{size} image: "
                    f"{uv.min(0).round(1)}..{uv.max(0).round(1)}")
            cup_u = project_points(env.physics, camera, points["cup"], size)[:, 0]
            width = cup_u.max() - cup_u.min()
            assert width >= MIN_CUP_PX[task], f"{setting}: cup only {width:.1f} px wide"


def test_projection_matches_the_renderer():
    """The projected cup centre lands on a cup pixel of a segmentation render."""
    import mujoco

    env = make_composer_env("coffee", "robot", random_state=4)
    env.reset()
    physics, camera = env.physics, env.task.root_entity.camera
    gid = physics.model.name2id("cup/cup_body", "geom")
    u, v = project_points(physics, camera, physics.data.geom_xpos[gid], 64)[0]
    renderer = mujoco.Renderer(physics.model.ptr, 64, 64)
    try:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(physics.data.ptr, camera=int(physics.bind(camera).element_id))
        seg = renderer.render()
    finally:
        renderer.close()
    assert seg[int(v), int(u), 0] == gid and seg[int(v), int(u), 1] == mujoco.mjtObj.mjOBJ_GEOM


def test_camera_pitch_swings_the_framing_about_its_target():
    """``task.sim.camera_pitch`` keeps target, distance and lens and changes only the angle;
    the lab's own framing is the 50-deg one, and a pitch outside [5, 85] fails fast."""
    from avid_rl.sim.arena import COFFEE_CAMERA, framing_pitch, pitched

    assert framing_pitch(COFFEE_CAMERA) == pytest.approx(50.0, abs=0.1)
    same = pitched(COFFEE_CAMERA, framing_pitch(COFFEE_CAMERA))
    assert np.allclose(same.pos, COFFEE_CAMERA.pos, atol=1e-9)
    steep = pitched(COFFEE_CAMERA, 70.0)
    assert framing_pitch(steep) == pytest.approx(70.0)
    assert steep.target == COFFEE_CAMERA.target and steep.fovy == COFFEE_CAMERA.fovy
    dist = np.linalg.norm(np.subtract(COFFEE_CAMERA.pos, COFFEE_CAMERA.target))
    assert np.linalg.norm(np.subtract(steep.pos, steep.target)) == pytest.approx(dist)
    env = make_composer_env("reach", "robot", camera_pitch=70.0, random_state=3)
    assert env.task.root_entity.framing == steep
    base = make_composer_env("reach", "robot", random_state=3)
    env.reset()
    base.reset()
    assert not np.array_equal(env.task.camera.render(env.physics),
                              base.task.camera.render(base.physics))
    with pytest.raises(ValueError, match="camera_pitch"):
        make_composer_env("reach", "robot", camera_pitch=90.0)


def test_camera_fovy_and_target_zoom_in_on_a_point_without_turning_the_camera():
    """``task.sim.camera_target`` moves the camera parallel to itself and ``camera_fovy``
    narrows its lens: aimed at the cup, a 20-deg lens shows it 1.5x as large as the lab's
    30-deg framing, still in the middle of the image; bad values fail fast."""
    from avid_rl.sim.arena import COFFEE_CAMERA, aimed, framing_pitch, project_points, zoomed

    target = (-0.03, -0.05, 0.11)
    moved = aimed(COFFEE_CAMERA, target)
    assert np.allclose(np.subtract(moved.pos, moved.target),
                       np.subtract(COFFEE_CAMERA.pos, COFFEE_CAMERA.target))
    assert framing_pitch(moved) == pytest.approx(framing_pitch(COFFEE_CAMERA))
    assert zoomed(moved, 20.0).pos == moved.pos and zoomed(moved, 20.0).fovy == 20.0

    def cup_pixels(**kw):
        env = make_composer_env("reach", "robot", random_state=3, cup_spread=0.3, **kw)
        env.reset()
        cup = env.task.cup.bottom_pos(env.physics)
        pts = np.stack([cup, cup + [0.0, 0.0, 0.08]])  # the cup's bottom and rim
        return project_points(env.physics, env.task.root_entity.camera, pts, 64)

    lab, close = cup_pixels(), cup_pixels(camera_target=target, camera_fovy=20.0)
    scale = np.linalg.norm(close[1] - close[0]) / np.linalg.norm(lab[1] - lab[0])
    assert scale == pytest.approx(np.tan(np.radians(15)) / np.tan(np.radians(10)), rel=0.05)
    assert np.all((close > 8) & (close < 56))
    with pytest.raises(ValueError, match="camera_fovy"):
        make_composer_env("reach", "robot", camera_fovy=2.0)
    with pytest.raises(ValueError, match="camera_target"):
        make_composer_env("reach", "robot", camera_target=(0.0, 0.1))


@pytest.mark.parametrize("task", ["coffee", "reach"])
def test_arm_low_starts_the_open_gripper_beside_the_cup(task):
    """``arm_low`` (opt-in for random data) starts the tcp low and near the cup, with the
    fingers above the rim when over it, and leaves the cup standing; the default random
    data does not use it unless data.robot_random.settings names it."""
    from avid_rl.sim.props import CUP_HEIGHT
    from avid_rl.sim.tasks.coffee import ARM_LOW_XY, ARM_LOW_Z

    assert "arm_low" in settings_for(task)
    assert "arm_low" not in settings_for(task, opt_in=False)
    assert settings_for(task, opt_in=False)[0] == "default"
    env = make_composer_env(task, "robot", setting="arm_low", cup_spread=0.3, random_state=4)
    for _ in range(5):
        env.reset()
        ee = env.task.embodiment.ee_pos(env.physics)
        cup = env.task.cup.bottom_pos(env.physics)
        assert np.all(np.abs(ee[:2] - cup[:2]) <= ARM_LOW_XY + 0.01), (ee, cup)
        assert ARM_LOW_Z[0] - 0.01 <= ee[2] - cup[2] <= ARM_LOW_Z[1] + 0.01, (ee, cup)
        if np.linalg.norm(ee[:2] - cup[:2]) < 0.03:  # over the cup: fingers above its rim
            assert ee[2] - cup[2] > CUP_HEIGHT + 0.02, (ee, cup)
        assert env.task.cup.axis_up(env.physics) > 0.99
        assert not env.task.unrecoverable(env.physics)


def test_grip_beside_cup_starts_the_closed_fingers_next_to_the_standing_cup():
    """``grip_beside_cup`` (opt-in for random data) starts the fingers closed on nothing
    beside the standing cup, about its grasp height: the near miss C_1 must learn is
    not done. Nothing is held and no stage is done at the start."""
    from avid_rl.sim.props import CUP_GRASP_HEIGHT, CUP_RADIUS
    from avid_rl.sim.tasks.coffee import BESIDE_CUP_GAP, BESIDE_CUP_Z

    assert "grip_beside_cup" in settings_for("coffee")
    assert "grip_beside_cup" not in settings_for("coffee", opt_in=False)
    env = make_composer_env("coffee", "robot", setting="grip_beside_cup", random_state=3)
    for _ in range(5):
        env.reset()
        task, physics = env.task, env.physics
        ee, cup = task.embodiment.ee_pos(physics), task.cup.bottom_pos(physics)
        gap = np.linalg.norm(ee[:2] - cup[:2]) - CUP_RADIUS
        assert BESIDE_CUP_GAP[0] - 0.005 <= gap <= BESIDE_CUP_GAP[1] + 0.005, (ee, cup)
        assert (BESIDE_CUP_Z[0] - 0.01 <= ee[2] - cup[2] - CUP_GRASP_HEIGHT
                <= BESIDE_CUP_Z[1] + 0.01), (ee, cup)
        assert task.embodiment.grip(physics) > 0.9  # closed on nothing
        assert not task.embodiment.holding_cup(physics) and task.stage == 0
        assert task.cup.axis_up(physics) > 0.99


@pytest.mark.parametrize("setting, closed", [("grip_over_cup", True),
                                             ("hover_over_cup", False)])
def test_over_cup_settings_start_the_fingers_above_the_standing_cup(setting, closed):
    """``grip_over_cup`` / ``hover_over_cup`` (opt-in for random data) start the fingers
    closed on nothing / open just over the standing cup, pads above its rim: the near
    misses rung 2's planner stops on. Nothing is held, the cup stands and no stage is done
    at the start."""
    from avid_rl.sim.props import CUP_HEIGHT
    from avid_rl.sim.tasks.coffee import OVER_CUP_XY

    assert setting in settings_for("coffee")
    assert setting not in settings_for("coffee", opt_in=False)
    env = make_composer_env("coffee", "robot", setting=setting, random_state=3)
    for _ in range(5):
        env.reset()
        task, physics = env.task, env.physics
        ee, cup = task.embodiment.ee_pos(physics), task.cup.bottom_pos(physics)
        assert np.all(np.abs(ee[:2] - cup[:2]) <= OVER_CUP_XY + 0.005), (ee, cup)
        assert CUP_HEIGHT + 0.01 < ee[2] - cup[2] < CUP_HEIGHT + 0.16, (ee, cup)
        grip = task.embodiment.grip(physics)
        assert grip > 0.9 if closed else grip < 0.1  # closed on nothing, or open
        assert not task.embodiment.holding_cup(physics) and task.stage == 0
        assert task.cup.axis_up(physics) > 0.99


def test_grip_switch_random_data_carries_a_handed_over_cup():
    """``data.robot_random.grip_switch``: the AR(1) grip drops a cup handed to the gripper
    within a few steps; a binary grip that starts shut on it and rarely switches carries it
    for most of a segment (what the world model needs to see of a carry)."""
    from avid_rl.data.collect import SmoothRandomPolicy, check_grip_switch
    from avid_rl.envs.avid_env import AvidEnv

    for bad in (0, 1.5, True, "often"):
        with pytest.raises(ValueError, match="grip_switch"):
            check_grip_switch(bad)
    env = AvidEnv("coffee", "robot", setting="cup_in_gripper", seed=3)
    held = {}
    for switch in (None, 0.05):
        held[switch] = 0
        for episode in range(6):
            env.reset()
            policy = SmoothRandomPolicy(np.random.default_rng(episode), grip_switch=switch)
            policy.reset(env)
            for _ in range(20):
                action = policy(env)
                if switch is not None:
                    assert abs(action[3]) == 1.0
                env.composer_env.step(action)
                held[switch] += env.composer_env.task.embodiment.holding_cup(env.physics)
    assert held[0.05] > 3 * held[None], held


def test_gripper_around_cup_starts_the_open_fingers_at_the_grasp():
    """``gripper_around_cup`` (opt-in for random data) starts the open fingers around the
    standing cup at its grasp height, so smooth random actions record real grasps (the
    predicate's 0 -> 1 change) that the default settings never do."""
    from avid_rl.data.collect import SmoothRandomPolicy
    from avid_rl.sim.props import CUP_GRASP_HEIGHT
    from avid_rl.sim.tasks.coffee import AROUND_CUP_XY, AROUND_CUP_Z

    assert "gripper_around_cup" in settings_for("coffee")
    assert "gripper_around_cup" not in settings_for("coffee", opt_in=False)
    env = make_composer_env("coffee", "robot", setting="gripper_around_cup", random_state=7)
    grasped = 0
    for episode in range(10):
        env.reset()
        ee = env.task.embodiment.ee_pos(env.physics)
        cup = env.task.cup.bottom_pos(env.physics)
        assert np.all(np.abs(ee[:2] - cup[:2]) <= AROUND_CUP_XY + 0.005), (ee, cup)
        assert (AROUND_CUP_Z[0] - 0.01 <= ee[2] - cup[2] - CUP_GRASP_HEIGHT
                <= AROUND_CUP_Z[1] + 0.01), (ee, cup)
        assert env.task.stage == 0 and not env.task.embodiment.holding_cup(env.physics)
        assert env.task.cup.axis_up(env.physics) > 0.99
        policy = SmoothRandomPolicy(np.random.default_rng(episode))
        policy.reset(None)
        for _ in range(30):
            env.step(policy(None))
        grasped += env.task.stage >= 1  # the stage never goes back: reached at some step
    assert grasped >= 1, grasped
