"""Rung 1 of the diagnostic ladder: SimCEM plans in the real simulator without touching it."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from avid_rl import config_dir
from avid_rl.diagnostics import (
    SimCEM,
    predicate_prob,
    quantity_predicates,
    shaped_reward,
    sim_quantities,
)
from avid_rl.envs.avid_env import AvidEnv, make_env
from avid_rl.runs.components import SimRobot

SMALL = dict(horizon=3, num_candidates=32, num_elites=4, iterations=2)


@pytest.fixture(scope="module")
def cfg():
    with initialize_config_dir(config_dir(), version_base="1.3"):
        return compose("config", overrides=["preset=smoke"])


def robot(cfg, setting: str = "default", seed: int = 3, task: str = "coffee") -> SimRobot:
    if task != cfg.task.name:
        with initialize_config_dir(config_dir(), version_base="1.3"):
            cfg = compose("config", overrides=["preset=smoke", f"task={task}"])
    bot = SimRobot(make_env(cfg, "robot", setting=setting, seed=seed))
    bot.reset()
    return bot


def mj_state(env: AvidEnv) -> np.ndarray:
    m, d = env.physics.model.ptr, env.physics.data.ptr
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    out = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, out, spec)
    return out


def test_act_shape_range_and_live_physics_untouched(cfg) -> None:
    env = robot(cfg).env
    before, stage = mj_state(env), env._stage
    xpos = env.physics.data.site_xpos.copy()
    cem = SimCEM(**SMALL, seed=0)
    action = cem.act(env, 1)
    assert action.dtype == torch.float32 and action.shape == (4,)
    assert bool(((action >= -1) & (action <= 1)).all())
    np.testing.assert_array_equal(mj_state(env), before)  # bit-identical
    np.testing.assert_array_equal(env.physics.data.site_xpos, xpos)
    assert env._stage == stage
    assert cem.last_plan.shape == (3, 4)


def test_last_reward_and_action_repeat(cfg) -> None:
    env = robot(cfg).env
    before = mj_state(env)
    cem = SimCEM(**SMALL, reward_on="last", action_repeat=2, seed=0)
    first = cem.act(env, 1)
    assert torch.equal(cem.act(env, 1), first)  # held between replans
    assert cem.predict(env, cem.last_plan, last_only=True)["ee_pos"].shape == (1, 1, 3)
    assert cem.predict(env, cem.last_plan)["ee_pos"].shape == (1, 6, 3)  # H * repeat steps
    np.testing.assert_array_equal(mj_state(env), before)


def test_rollout_prediction_matches_real_env(cfg) -> None:
    # Holding the cup makes this contact-rich. The rollout reproduces dm_control's legacy
    # stepping (mocap target one substep late, live warm start, float32 actions), so the
    # match is bit-exact in practice; 1e-9 m leaves room only for libm/threading noise.
    bot = robot(cfg, "cup_in_gripper")
    env = bot.env
    cem = SimCEM(**SMALL, seed=1)
    plan = cem.plan(env, 2)
    pred = cem.predict(env, plan)
    task = env.composer_env.task
    for t in range(3):
        _, state = bot.step(torch.as_tensor(plan[t]))
        ee, cup = task.embodiment.ee_pos(env.physics), task.cup.bottom_pos(env.physics)
        np.testing.assert_allclose(pred["ee_pos"][0, t], ee, rtol=0, atol=1e-9)
        np.testing.assert_allclose(pred["cup_pos"][0, t], cup, rtol=0, atol=1e-9)
        assert pred["cup_held"][0, t] == float(state["cup_grasped"])
        one = {k: v[0, t:t + 1] for k, v in pred.items()}
        np.testing.assert_array_equal(quantity_predicates("coffee", one)[0],
                                      state["predicates"].numpy())


@pytest.mark.parametrize("task,setting", [("coffee", "cup_in_gripper"),
                                          ("cup_retrieval", "default"),
                                          ("cup_retrieval", "drawer_open")])
def test_quantities_and_predicates_mirror_the_task(cfg, task: str, setting: str) -> None:
    env = robot(cfg, setting, task=task).env
    q = sim_quantities(env)
    priv = env.composer_env.task.privileged_state(env.physics)  # float32
    for ours, theirs in [("ee_pos", "ee_pos"), ("cup_pos", "cup_pos"), ("grip", "grip"),
                         ("cup_up", "cup_upright"), ("cup_held", "cup_grasped")]:
        np.testing.assert_allclose(q[ours][0], priv[theirs].reshape(q[ours][0].shape),
                                   atol=1e-6)
    preds = env.composer_env.task.stage_predicates(env.physics)
    np.testing.assert_array_equal(quantity_predicates(task, q)[0], preds)
    for stage in range(1, env.num_stages + 1):
        assert predicate_prob(env, stage) == float(preds[stage - 1])
        assert shaped_reward(task, q, stage).shape == (1,)
    assert shaped_reward(task, q, 0).shape == (1,)


def test_reach_predicates_mirror_the_task_along_a_scripted_demo(cfg) -> None:
    """Both of reach's stage predicates become true on the way, and the quantity version
    agrees with the task's own at every step (so rung 1 scores what evaluation scores)."""
    from avid_rl.sim.scripted import ScriptedController

    env = robot(cfg, task="reach").env
    composer_env = env.composer_env
    controller = ScriptedController("reach", "robot", rng=0, noise=0.0)
    controller.reset(composer_env)
    seen = np.zeros(2, dtype=bool)
    for _ in range(45):
        composer_env.step(controller.act())
        preds = composer_env.task.stage_predicates(env.physics)
        np.testing.assert_array_equal(quantity_predicates("reach", sim_quantities(env))[0], preds)
        seen |= preds
    assert seen.all()


def test_mpc_reduces_gripper_to_cup_distance(cfg) -> None:
    bot = robot(cfg)
    env = bot.env

    def distance() -> float:
        q = sim_quantities(env)
        return float(np.linalg.norm(q["ee_pos"][0] - q["cup_grasp"][0]))

    start = distance()
    cem = SimCEM(**SMALL, seed=0)
    for _ in range(5):
        bot.step(cem.act(env, 1))
    assert distance() < 0.75 * start, (start, distance())


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="reward_on"):
        SimCEM(reward_on="first")
    with pytest.raises(ValueError, match="num_elites"):
        SimCEM(num_candidates=4, num_elites=5)
    with pytest.raises(ValueError, match="stage"):
        shaped_reward("coffee", {}, 4)
    with pytest.raises(ValueError, match="unknown task"):
        shaped_reward("tea", {}, 1)
