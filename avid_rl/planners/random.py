"""Uniform random actions behind the planner API: the no-planning baseline and EXPLORE."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from avid_rl import keys
from avid_rl.planners.base import LatentPlannerBase, RewardFn, action_bounds


class RandomPlanner(LatentPlannerBase):
    """Samples actions uniformly in ``[action_low, action_high]^A``.

    ``model`` and ``reward_fn`` are accepted (and ignored) so that every ``planner`` config
    is instantiated the same way (``cfg(model=..., reward_fn=...)``).
    """

    def __init__(self, model: nn.Module | None = None, reward_fn: RewardFn | None = None,
                 action_dim: int = 4, horizon: int = 1,
                 action_low: float | Sequence[float] = -1.0,
                 action_high: float | Sequence[float] = 1.0, in_key: str = keys.LATENT,
                 out_key: str = keys.ACTION, seed: int | None = None) -> None:
        super().__init__(model, action_dim, in_key, out_key)
        low, high = action_bounds(action_low, action_high, action_dim)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.reward_fn = reward_fn
        self.horizon, self.action_low, self.action_high = int(horizon), low, high
        self.generator = torch.Generator()
        self.seed = None if seed is None else int(seed)
        if seed is not None:
            self.generator.manual_seed(int(seed))

    def plan(self, latent: torch.Tensor) -> torch.Tensor:
        """Random sequences ``[B, H, A]``."""
        u = torch.rand(latent.shape[0], self.horizon, self.action_dim, generator=self.generator)
        return (self.action_low + (self.action_high - self.action_low) * u).to(latent)

    def act(self, latent: torch.Tensor) -> torch.Tensor:
        return self.plan(latent)[:, 0]
