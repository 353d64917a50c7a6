"""Adapters from the real components to the stage machine's protocols."""

from __future__ import annotations

import torch

from avid_rl.envs import AvidEnv
from avid_rl.planners import LatentCEM
from avid_rl.runs.components import LatentPlanner, SimRobot
from avid_rl.world_model import WorldModel


def test_sim_robot_snapshot_restores_the_same_scene() -> None:
    robot = SimRobot(AvidEnv("coffee", "robot", seed=0))
    pixels, state = robot.reset(seed=5)
    assert pixels.dtype == torch.uint8 and state["predicates"].shape == (3,)
    assert "unrecoverable" in state
    push = torch.tensor([0.5, 0.2, -0.3, 1.0])
    for _ in range(3):
        robot.step(push)
    snap = robot.snapshot()
    after = [robot.step(push)[0] for _ in range(3)]
    robot.restore(snap)
    assert torch.equal(torch.stack([robot.step(push)[0] for _ in range(3)]), torch.stack(after))
    # a fresh process (new env, nothing stepped yet) resumes into the very same scene
    other = SimRobot(AvidEnv("coffee", "robot", seed=1))
    other.restore(snap)
    assert torch.equal(other.step(push)[0], after[0])


def test_latent_planner_returns_one_bounded_action() -> None:
    model = WorldModel(latent_dim=4, channels=8, dynamics_hidden=[16])
    cem = LatentCEM(model, reward_fn=lambda z: -z.pow(2).sum(-1), horizon=3,
                    num_candidates=16, num_elites=4, iterations=2)
    planner = LatentPlanner(cem)
    planner.reset()
    action = planner.plan(torch.zeros(1, 4), lambda z: -(z - 1).pow(2).sum(-1))
    assert action.shape == (4,) and action.abs().max() <= 1.0


def test_robot_env_is_the_transform_chain_and_scores_the_goal_stage() -> None:
    """The online loop's robot: TransformedEnv(AvidEnv, Compose(LatentEncode,
    ClassifierReward)); its specs hold, and each step's reward is log C of the goal stage
    the stage machine wrote into that step (not a closure or a stale attribute)."""
    from hydra import compose, initialize_config_dir
    from torchrl.envs import TransformedEnv
    from torchrl.envs.utils import check_env_specs

    from avid_rl import config_dir, keys
    from avid_rl.runs.components import build_classifiers, build_world_model, robot_env

    with initialize_config_dir(config_dir(), version_base="1.3"):
        cfg = compose("config", overrides=["preset=smoke"])
    torch.manual_seed(0)
    model, clf = build_world_model(cfg).eval(), build_classifiers(cfg)
    robot = robot_env(cfg, 3, model, clf)
    assert isinstance(robot.env, TransformedEnv)
    check_env_specs(robot.env, seed=0)
    pixels, state = robot.reset(seed=4)
    assert torch.allclose(state[keys.LATENT], model.encode(pixels)[0], atol=1e-6)
    for goal in (2, 0, 1):
        pixels, state = robot.step(torch.tensor([0.3, -0.2, 0.1, 0.0]), goal=goal)
        latent = model.encode(pixels)[0]
        assert torch.allclose(state[keys.LATENT], latent, atol=1e-6)
        assert torch.allclose(state[keys.REWARD].reshape(()), clf.log_prob(latent, goal),
                              atol=1e-5)
    # the privileged entries are still there for the oracle and evaluation
    assert state["predicates"].shape == (cfg.task.num_stages,)
