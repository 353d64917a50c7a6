"""The reference planner: TorchRL's own ``CEMPlanner`` over a ``ModelBasedEnvBase``.

``LatentModelEnv`` wraps the same world-model dynamics (mean transition) and reward
function as a TorchRL model-based env (observation ``latent``, bounded action, reward
``[1]``, optional predicted ``done``), so ``torchrl.modules.CEMPlanner`` can plan through
``env.rollout``. It is kept as the baseline ``LatentCEM`` is measured against
(``benchmarks/bench_planner.py``) and as a swap-in (``planner=torchrl_cem``).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase
from torchrl.modules import CEMPlanner

from avid_rl import keys
from avid_rl.planners.base import DoneFn, LatentPlannerBase, RewardFn


class _Transition(nn.Module):
    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.model.transition(latent, action)


class _FnHolder(nn.Module):
    """Calls ``self.fn`` (replaceable at runtime: the stage's reward changes)."""

    def __init__(self, fn: RewardFn | DoneFn, kind: str) -> None:
        super().__init__()
        self.fn, self.kind = fn, kind

    def forward(self, latent: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        out = self.fn(latent).unsqueeze(-1)
        if self.kind == "reward":
            return out.to(latent.dtype)
        done = out.to(torch.bool)
        return done, done.clone()


class LatentModelEnv(ModelBasedEnvBase):
    """A ``ModelBasedEnvBase`` whose state is the world-model latent.

    ``reset(TensorDict(latent=...))`` starts from the given latents (zeros if absent); a
    step applies ``model.transition`` and writes ``reward = reward_fn(next latent)`` and,
    with ``done_fn``, ``terminated``/``done``.
    """

    def __init__(self, model: nn.Module, reward_fn: RewardFn, latent_dim: int, action_dim: int = 4,
                 done_fn: DoneFn | None = None, action_low: float = -1.0,
                 action_high: float = 1.0, device: str | torch.device = "cpu") -> None:
        reward = _FnHolder(reward_fn, "reward")
        mods = [
            TensorDictModule(_Transition(model), in_keys=[keys.LATENT, keys.ACTION],
                             out_keys=[keys.LATENT]),
            TensorDictModule(reward, in_keys=[keys.LATENT], out_keys=[keys.REWARD]),
        ]
        if done_fn is not None:
            mods.append(TensorDictModule(_FnHolder(done_fn, "done"), in_keys=[keys.LATENT],
                                         out_keys=[keys.TERMINATED, keys.DONE]))
        super().__init__(TensorDictSequential(*mods), device=device, batch_size=torch.Size([]))
        self._reward = reward
        self.latent_dim = int(latent_dim)
        self.observation_spec = Composite(latent=Unbounded((latent_dim,)))
        self.state_spec = Composite(latent=Unbounded((latent_dim,)))
        self.action_spec = Bounded(action_low, action_high, (action_dim,))
        self.reward_spec = Unbounded((1,))

    def set_reward_fn(self, fn: RewardFn) -> None:
        self._reward.fn = fn

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        batch = tensordict.batch_size if tensordict is not None else self.batch_size
        latent = None if tensordict is None else tensordict.get(keys.LATENT, None)
        if latent is None:
            latent = torch.zeros(*batch, self.latent_dim, device=self.device)
        return TensorDict({keys.LATENT: latent}, batch_size=batch, device=self.device)


class TorchRLCEM(LatentPlannerBase):
    """``torchrl.modules.CEMPlanner`` on :class:`LatentModelEnv`, behind the planner API.

    Same arguments as :class:`~avid_rl.planners.LatentCEM` where TorchRL has them
    (``iterations`` = CEMPlanner's ``optim_steps``, ``num_elites`` = ``top_k``). TorchRL's
    CEM has no warm start, std floor, action repeat or last-step reward and always starts
    from N(0, 1), so it only returns the first action (``act``), not a whole plan.
    """

    def __init__(self, model: nn.Module, reward_fn: RewardFn, action_dim: int = 4,
                 horizon: int = 10, num_candidates: int = 1000, num_elites: int = 100,
                 iterations: int = 5, done_fn: DoneFn | None = None,
                 latent_dim: int | None = None, in_key: str = keys.LATENT,
                 out_key: str = keys.ACTION) -> None:
        super().__init__(model, action_dim, in_key, out_key)
        latent_dim = latent_dim or int(getattr(model, "latent_dim", 0))
        if latent_dim < 1:
            raise ValueError("latent_dim is needed (the model has no latent_dim attribute)")
        if not 1 <= num_elites <= num_candidates:
            raise ValueError(f"num_elites must be in [1, num_candidates={num_candidates}], "
                             f"got {num_elites}")
        self.env = LatentModelEnv(model, reward_fn, latent_dim, action_dim, done_fn=done_fn)
        self.planner = CEMPlanner(self.env, planning_horizon=horizon, optim_steps=iterations,
                                  num_candidates=num_candidates, top_k=num_elites)
        self._reward_fn = reward_fn

    @property
    def reward_fn(self) -> RewardFn:
        return self._reward_fn

    @reward_fn.setter
    def reward_fn(self, fn: RewardFn) -> None:
        self._reward_fn = fn
        self.env.set_reward_fn(fn)

    @torch.no_grad()
    def act(self, latent: torch.Tensor) -> torch.Tensor:
        """First action ``[B, A]`` of TorchRL's CEM plan from latents ``[B, D]``."""
        td = TensorDict({keys.LATENT: latent}, batch_size=latent.shape[:1])
        return self.planner(td).get(keys.ACTION)
