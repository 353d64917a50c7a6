"""`AvidEnv`: a TorchRL ``EnvBase`` over the dm_control composer lab.

TorchRL's ``DMControlWrapper`` only accepts ``dm_control.suite`` environments, so this
wraps ``composer.Environment`` directly. Learned components see ``pixels`` only; ``stage``
and the privileged ``state`` entries exist for oracles, evaluation and data labelling.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from avid_rl import keys

EMBODIMENTS = ("robot", "human")


class AvidEnv(EnvBase):
    """One composer env (a task, an embodiment, a setting) with TorchRL specs.

    ``stage`` is the highest stage reached so far in the episode, advanced strictly in
    order: stage ``i`` counts only once stage ``i - 1`` has been reached.
    """

    batch_locked = True

    def __init__(
        self,
        task: str = "coffee",
        embodiment: str = "robot",
        setting: str = "default",
        image_size: int = 64,
        control_timestep: float = 0.05,
        shadows: bool = False,
        workspace_low: Sequence[float] | None = None,
        workspace_high: Sequence[float] | None = None,
        max_steps: int | None = None,
        terminate_on_success: bool = False,
        seed: int | None = None,
        device: str | torch.device = "cpu",
        task_kwargs: dict[str, Any] | None = None,
    ) -> None:
        from avid_rl.sim import make_composer_env

        if embodiment not in EMBODIMENTS:
            raise ValueError(f"unknown embodiment {embodiment!r}; choose one of {EMBODIMENTS}")
        if max_steps is not None and max_steps <= 0:
            raise ValueError(f"max_steps must be positive, got {max_steps}")
        super().__init__(device=device, batch_size=torch.Size([]))
        self.task_name, self.embodiment, self.setting = task, embodiment, setting
        self.max_steps = max_steps
        self.terminate_on_success = terminate_on_success
        self._rng = np.random.RandomState(seed)
        ws = {}
        if workspace_low is not None:
            ws["workspace_low"] = tuple(workspace_low)
        if workspace_high is not None:
            ws["workspace_high"] = tuple(workspace_high)
        self.composer_env = make_composer_env(
            task=task,
            embodiment=embodiment,
            setting=setting,
            image_size=image_size,
            control_timestep=control_timestep,
            shadows=shadows,
            random_state=self._rng,
            **ws,
            **(task_kwargs or {}),
        )
        self.num_stages: int = int(self.composer_env.task.num_stages)
        self._stage = 0
        self._steps = 0
        self.last_timestep = None  # the dm_env TimeStep behind the latest observation
        self._make_specs(image_size)

    # ------------------------------------------------------------------ specs
    def _make_specs(self, image_size: int) -> None:
        self.composer_env.reset()
        priv = self.composer_env.task.privileged_state(self.composer_env.physics)
        state = Composite(
            predicates=Binary(n=self.num_stages, shape=(self.num_stages,), dtype=torch.bool),
            **{
                name: Unbounded(shape=np.asarray(value).shape, dtype=torch.float32)
                for name, value in priv.items()
            },
        )
        self.observation_spec = Composite(
            {
                keys.PIXELS: Bounded(0, 255, (image_size, image_size, 3), dtype=torch.uint8),
                keys.STAGE: Bounded(0, self.num_stages, (1,), dtype=torch.int64),
                keys.STATE: state,
            }
        )
        self.action_spec = Bounded(-1.0, 1.0, (4,), dtype=torch.float32)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32)
        flag = Categorical(2, shape=(1,), dtype=torch.bool)
        self.done_spec = Composite(
            {keys.DONE: flag, keys.TERMINATED: flag.clone(), keys.TRUNCATED: flag.clone()}
        )

    @property
    def physics(self):
        """The live MuJoCo physics (privileged; for oracles, paired renders, scripts)."""
        return self.composer_env.physics

    # ------------------------------------------------------------- stepping
    def _observe(self, timestep) -> TensorDict:
        task, physics = self.composer_env.task, self.composer_env.physics
        predicates = np.asarray(task.stage_predicates(physics), dtype=bool)
        while self._stage < self.num_stages and predicates[self._stage]:
            self._stage += 1
        state = {
            name: torch.as_tensor(np.asarray(v, dtype=np.float32))
            for name, v in task.privileged_state(physics).items()
        }
        state["predicates"] = torch.as_tensor(predicates)
        self.last_timestep = timestep
        pixels = np.ascontiguousarray(timestep.observation[keys.PIXELS])
        return TensorDict(
            {
                keys.PIXELS: torch.from_numpy(pixels),
                keys.STAGE: torch.tensor([self._stage], dtype=torch.int64),
                keys.STATE: TensorDict(state, []),
            },
            batch_size=[],
            device=self.device,
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDict:
        self._stage = 0
        self._steps = 0
        timestep = self.composer_env.reset()
        out = self._observe(timestep)
        out.set(keys.DONE, torch.zeros(1, dtype=torch.bool))
        out.set(keys.TERMINATED, torch.zeros(1, dtype=torch.bool))
        out.set(keys.TRUNCATED, torch.zeros(1, dtype=torch.bool))
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDict:
        action = tensordict.get(keys.ACTION).detach().cpu().numpy().astype(np.float64)
        timestep = self.composer_env.step(np.clip(action, -1.0, 1.0))
        self._steps += 1
        out = self._observe(timestep)
        terminated = self.terminate_on_success and self._stage >= self.num_stages
        truncated = self.max_steps is not None and self._steps >= self.max_steps
        out.set(keys.REWARD, torch.zeros(1, dtype=torch.float32))
        out.set(keys.TERMINATED, torch.tensor([terminated]))
        out.set(keys.TRUNCATED, torch.tensor([truncated]))
        out.set(keys.DONE, torch.tensor([terminated or truncated]))
        return out

    def _set_seed(self, seed: int | None) -> None:
        self._rng.seed(seed)

    def unrecoverable(self) -> bool:
        """True when the simulated person would have to step in (cup toppled, off table)."""
        return bool(self.composer_env.task.unrecoverable(self.composer_env.physics))


def make_env(
    cfg: Any,
    embodiment: str = "robot",
    setting: str = "default",
    seed: int | None = None,
    max_steps: int | None = None,
) -> AvidEnv:
    """Build an :class:`AvidEnv` from the main config's ``task`` and ``env`` sections."""
    task_kwargs = dict(cfg.task.get("sim") or {})
    env_cfg = cfg.env
    return AvidEnv(
        task=cfg.task.name,
        embodiment=embodiment,
        setting=setting,
        image_size=int(env_cfg.image_size),
        control_timestep=float(env_cfg.control_timestep),
        shadows=bool(env_cfg.shadows),
        workspace_low=list(env_cfg.workspace.low),
        workspace_high=list(env_cfg.workspace.high),
        max_steps=max_steps,
        seed=seed,
        task_kwargs={"max_speed": float(env_cfg.max_speed), **task_kwargs},
    )
