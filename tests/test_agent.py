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
