"""TorchRL transforms: pixels -> latent (``LatentEncode``), latent -> reward (``ClassifierReward``).

Both work on reset and on step inside a ``TransformedEnv``, keep the input keys, and
declare their outputs in the specs (``latent`` float32 ``[D]`` in the observation spec;
``reward`` float32 ``[1]`` in the reward spec), so ``check_env_specs`` passes.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

from avid_rl import keys
from avid_rl.world_model.classifiers import StageClassifiers
from avid_rl.world_model.model import WorldModel


class LatentEncode(Transform):
    """Writes ``latent`` = encoder mean (``mode="mean"``) or a sample of q(s | pixels)."""

    def __init__(self, model: WorldModel, mode: str = "mean",
                 in_keys: Sequence[str] = (keys.PIXELS,),
                 out_keys: Sequence[str] = (keys.LATENT,)) -> None:
        if mode not in ("mean", "sample"):
            raise ValueError(f"mode must be 'mean' or 'sample', got {mode!r}")
        if len(in_keys) != 1 or len(out_keys) != 1:
            raise ValueError(f"LatentEncode maps one key to one key, got {in_keys} -> {out_keys}")
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        self.model, self.mode = model, mode

    @torch.no_grad()
    def _apply_transform(self, pixels: torch.Tensor) -> torch.Tensor:
        mean, std = self.model.encode(pixels)
        if self.mode == "sample":
            return mean + std * torch.randn_like(std)
        return mean

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
               ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        pix = observation_spec[self.in_keys[0]]
        shape = pix.shape[:-3]
        if tuple(pix.shape[-3:]) != (self.model.image_size, self.model.image_size, 3):
            raise ValueError(f"{self.in_keys[0]!r} spec is {tuple(pix.shape)}, the model "
                             f"expects [..., {self.model.image_size}, {self.model.image_size}, 3]")
        observation_spec[self.out_keys[0]] = Unbounded(
            (*shape, self.model.latent_dim), dtype=torch.float32, device=pix.device)
        return observation_spec


class ClassifierReward(Transform):
    """Writes ``reward = log C_g(latent of the next frame)`` (shape ``[..., 1]``) on every step.

    The goal stage ``g`` is read from the action TensorDict's ``stage_key``
    (``keys.GOAL_STAGE``, int64 ``[..., 1]``): the stage machine writes the stage it works
    towards (or the one before it, for the reset behaviour) into every step it takes. A step
    without that key is scored with the ``stage`` attribute (a plain rollout, specs checks).
    """

    def __init__(self, classifiers: StageClassifiers, stage: int = 1,
                 in_keys: Sequence[str] = (keys.LATENT,),
                 out_keys: Sequence[str] = (keys.REWARD,),
                 stage_key: str | None = keys.GOAL_STAGE) -> None:
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        self.classifiers = classifiers
        self.stage = stage
        self.stage_key = stage_key

    @property
    def stage(self) -> int:
        return self._stage

    @stage.setter
    def stage(self, value: int) -> None:
        value = int(value)
        if not 0 <= value <= self.classifiers.num_stages:
            raise ValueError(f"stage must be in 0..{self.classifiers.num_stages}, got {value}")
        self._stage = value

    @torch.no_grad()
    def _apply_transform(self, latent: torch.Tensor) -> torch.Tensor:
        return self.classifiers.log_prob(latent, self.stage).unsqueeze(-1)

    def _latent(self, next_tensordict: TensorDictBase) -> torch.Tensor:
        latent = next_tensordict.get(self.in_keys[0], None)
        if latent is None:
            raise KeyError(f"ClassifierReward needs {self.in_keys[0]!r} (put LatentEncode first)")
        return latent

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.out_keys[0], self._apply_transform(self._latent(next_tensordict)))
        return next_tensordict

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
              ) -> TensorDictBase:
        goal = tensordict.get(self.stage_key, None) if self.stage_key is not None else None
        if goal is None:
            return self._call(next_tensordict)
        latent = self._latent(next_tensordict)
        goal = torch.as_tensor(goal).reshape(latent.shape[:-1])
        reward = torch.empty(latent.shape[:-1], dtype=torch.float32, device=latent.device)
        for g in goal.unique().tolist():  # usually one goal for the whole batch
            if not 0 <= int(g) <= self.classifiers.num_stages:
                raise ValueError(f"{self.stage_key!r} = {int(g)}: must be in "
                                 f"0..{self.classifiers.num_stages}")
            mask = goal == g
            reward[mask] = self.classifiers.log_prob(latent[mask], int(g)).to(torch.float32)
        next_tensordict.set(self.out_keys[0], reward.unsqueeze(-1))
        return next_tensordict

    def transform_reward_spec(self, reward_spec: TensorSpec) -> TensorSpec:
        parent = self.parent
        batch = parent.batch_size if parent is not None else torch.Size([])
        device = parent.device if parent is not None else None
        spec = Unbounded((*batch, 1), dtype=torch.float32, device=device)
        if isinstance(reward_spec, Composite):
            reward_spec[self.out_keys[0]] = spec
            return reward_spec
        return spec
