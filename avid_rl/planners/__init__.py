"""Latent-space planners: ``LatentCEM`` (ours, fast), TorchRL's ``CEMPlanner`` (reference), random.

All are TorchRL policies (read ``latent`` or ``pixels``, write ``action``) built by Hydra
with ``_partial_: true``; the model and the reward function come at runtime:
``planner = instantiate(cfg.planner)(model=model, reward_fn=reward_fn)``.
"""

from avid_rl.planners.base import LatentPlannerBase
from avid_rl.planners.cem import LatentCEM
from avid_rl.planners.random import RandomPlanner
from avid_rl.planners.torchrl_cem import LatentModelEnv, TorchRLCEM

__all__ = ["LatentCEM", "LatentModelEnv", "LatentPlannerBase", "RandomPlanner", "TorchRLCEM"]
