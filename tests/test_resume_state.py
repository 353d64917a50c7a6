"""What shapes the next attempt is in the trainer's checkpoint: the planner's generator and
the world model's retraining counter (the two a resumed run used to lose)."""

from __future__ import annotations

import torch

from avid_rl.planners import LatentCEM
from avid_rl.runs.components import LatentModel, LatentPlanner
from avid_rl.world_model import WorldModel

SMALL = dict(latent_dim=8, image_size=32, channels=8, dynamics_hidden=[16, 16])


def _planner(model: WorldModel) -> LatentPlanner:
    return LatentPlanner(LatentCEM(model, lambda z: -z.pow(2).sum(-1), horizon=3,
                                   num_candidates=16, num_elites=2, iterations=2, seed=0))


def test_planner_rng_state_round_trip_gives_the_same_plan() -> None:
    torch.manual_seed(0)
    model = WorldModel(**SMALL)
    z = torch.randn(1, 8)
    reward = lambda s: -(s - 1).pow(2).sum(-1)  # noqa: E731
    first = _planner(model)
    first.plan(z, reward)  # advance the generator, as earlier attempts do
    state = first.rng_state()
    first.reset()
    expected = first.plan(z, reward)
    resumed = _planner(model)
    resumed.set_rng_state(state)
    assert torch.equal(resumed.plan(z, reward), expected)
    fresh = _planner(model)
    assert not torch.equal(fresh.plan(z, reward), expected)  # the state really matters


def test_latent_model_keeps_its_retraining_counter(tmp_path) -> None:
    model = LatentModel(WorldModel(**SMALL), {"seed": 0}, tmp_path)
    model.fits = 3
    other = LatentModel(WorldModel(**SMALL), {"seed": 0}, tmp_path)
    other.load_state_dict(model.state_dict())
    assert other.fits == 3
