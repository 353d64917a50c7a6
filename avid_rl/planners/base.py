"""Shared policy plumbing for the latent planners: TensorDict in, ``action`` out."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from avid_rl import keys

RewardFn = Callable[[torch.Tensor], torch.Tensor]  # latents [..., D] -> rewards [...]
DoneFn = Callable[[torch.Tensor], torch.Tensor]  # latents [..., D] -> bool [...]


def trial_seed(base: int | None, seed: int) -> int:
    """The seed of one evaluation trial's draws: the trial's seed mixed with the component's
    configured one (``None``: the trial's alone). Reseeding with it at every trial start makes
    a trial a function of its seed, not of how long the trials before it planned."""
    return int(seed) if base is None else (int(base) * 1_000_003 + int(seed)) % 2**63


def reseed_if_able(component: object, seed: int) -> None:
    """``component.reseed(seed)`` where it has one (a deterministic part has none)."""
    reseed = getattr(component, "reseed", None)
    if reseed is not None:
        reseed(seed)


class LatentPlannerBase(TensorDictModuleBase):
    """A TorchRL policy reading ``latent`` (or ``pixels``, encoded first) and writing ``action``.

    Subclasses implement ``act(latent [B, D]) -> action [B, A]`` on plain tensors; this base
    handles any leading batch shape (``[]`` for one env, ``[B]`` for a batch of envs) and
    the pixel case, where the world model's encoder mean is the start latent.
    """

    def __init__(self, model: torch.nn.Module | None, action_dim: int, in_key: str = keys.LATENT,
                 out_key: str = keys.ACTION) -> None:
        super().__init__()
        if in_key not in (keys.LATENT, keys.PIXELS):
            raise ValueError(f"in_key must be {keys.LATENT!r} or {keys.PIXELS!r}, got {in_key!r}")
        if in_key == keys.PIXELS and model is None:
            raise ValueError("in_key='pixels' needs a world model to encode with")
        self.model = model
        self.action_dim = int(action_dim)
        self.in_keys = [in_key]
        self.out_keys = [out_key]

    def act(self, latent: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def reset(self, env_ids: torch.Tensor | None = None) -> None:
        """Forget per-episode state (warm starts); ``env_ids`` limits it to some envs."""

    def reseed(self, seed: int) -> None:
        """Restart the sampling generator for one evaluation trial (:func:`trial_seed`)."""
        generator = getattr(self, "generator", None)
        if generator is not None:
            generator.manual_seed(trial_seed(getattr(self, "seed", None), seed))

    def rng_state(self) -> torch.Tensor | None:
        """The sampling generator's state (a checkpoint keeps it: resumed plans match)."""
        generator = getattr(self, "generator", None)
        return generator.get_state() if generator is not None else None

    def set_rng_state(self, state: torch.Tensor | None) -> None:
        generator = getattr(self, "generator", None)
        if state is not None and generator is not None:
            generator.set_state(torch.as_tensor(state))

    @torch.no_grad()
    def _latent_of(self, tensordict: TensorDictBase) -> torch.Tensor:
        value = tensordict.get(self.in_keys[0])
        if value is None:
            raise KeyError(f"planner input {self.in_keys[0]!r} missing from the tensordict "
                           f"(keys: {list(tensordict.keys())})")
        if self.in_keys[0] == keys.PIXELS:
            value = self.model.encode(value)[0]
        return value

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        latent = self._latent_of(tensordict)
        batch = latent.shape[:-1]
        action = self.act(latent.reshape(-1, latent.shape[-1]))
        tensordict.set(self.out_keys[0], action.reshape(*batch, self.action_dim))
        return tensordict


def action_bounds(action_low: float | Sequence[float], action_high: float | Sequence[float],
                  action_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Box bounds as float ``[A]`` tensors, from scalars (every dimension) or per-dimension
    lists (e.g. ``planner.action_high=[1,1,1,-0.9]`` keeps the gripper open)."""
    out = []
    for name, value in (("action_low", action_low), ("action_high", action_high)):
        t = torch.as_tensor(list(value) if isinstance(value, Sequence) else value,
                            dtype=torch.float32)
        if t.ndim > 1 or (t.ndim == 1 and t.numel() != action_dim):
            raise ValueError(f"{name} must be a number or {action_dim} numbers, got "
                             f"{list(value) if isinstance(value, Sequence) else value}")
        out.append(t.expand(action_dim).clone())
    low, high = out
    if not bool((low < high).all()):
        raise ValueError(f"need action_low < action_high in every dimension, got "
                         f"{low.tolist()}, {high.tolist()}")
    return low, high


def check_cem_sizes(horizon: int, num_candidates: int, num_elites: int, iterations: int,
                    action_repeat: int = 1, reward_on: str = "all") -> None:
    """The argument checks every CEM planner shares (latent, pixel, true simulator)."""
    if reward_on not in ("all", "last"):
        raise ValueError(f"reward_on must be 'all' or 'last', got {reward_on!r}")
    for name, v in dict(horizon=horizon, num_candidates=num_candidates,
                        iterations=iterations, action_repeat=action_repeat).items():
        if int(v) < 1:
            raise ValueError(f"{name} must be >= 1, got {v}")
    if not 1 <= num_elites <= num_candidates:
        raise ValueError(f"num_elites must be in [1, num_candidates={num_candidates}], "
                         f"got {num_elites}")
