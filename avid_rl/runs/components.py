"""The run's components from config: adapters to the stage machine's protocols, factories.

:class:`avid_rl.learning.stagewise.StageWiseTrainer` talks to four small protocols
(``Env``, ``Model``, ``Classifiers``, ``Planner``). The adapters here fit the simulator's
:class:`~avid_rl.envs.AvidEnv` (:class:`SimRobot`), the
:class:`~avid_rl.world_model.WorldModel` (:class:`LatentModel`) and any ``planner=`` choice
(:class:`LatentPlanner`) to them; the factories build each component from its config
section (``build_world_model``, ``build_classifiers``, ``build_planner``, ``algorithm_cfg``).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.envs import Compose, TransformedEnv

from avid_rl import keys
from avid_rl.data.storage import FrameDataset
from avid_rl.envs.avid_env import AvidEnv, make_env
from avid_rl.planners.base import reseed_if_able

RewardFn = Callable[[torch.Tensor], torch.Tensor]
# Everything MuJoCo integrates, including mocap targets and equality switches.
_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
# Model fields the tasks randomise per episode (prop placement, the human's look).
_RANDOMISED_MODEL_FIELDS = ("body_pos", "body_quat", "geom_pos", "geom_quat", "geom_size",
                            "geom_rgba")


class SimRobot:
    """The stage machine's ``Env`` over an :class:`AvidEnv` (robot embodiment), optionally
    behind AVID's TorchRL transform chain (:func:`robot_env`).

    Observations are ``(pixels, state)``; the state carries the privileged ``predicates``
    and ``unrecoverable`` for the oracle and the manual-intervention count, and, behind the
    chain, ``keys.LATENT`` (``LatentEncode``) and ``keys.REWARD`` (``ClassifierReward``:
    log C of the goal stage the step was taken towards, which :meth:`step` writes into the
    action TensorDict as ``keys.GOAL_STAGE``). Snapshots hold the full MuJoCo integration
    state, the per-episode randomised model fields and the env's RNG, so a resumed run
    continues from the very same scene and draws the same next ones.
    """

    def __init__(self, env: AvidEnv | TransformedEnv) -> None:
        self.env = env
        self.base: AvidEnv = env.base_env if isinstance(env, TransformedEnv) else env
        self.num_stages = self.base.num_stages
        self.action_dim = int(env.action_spec.shape[-1])
        self._td: TensorDict | None = None

    def _observation(self, td: TensorDict) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        self._td = td
        privileged = td.get(keys.STATE, None)
        state = {k: v for k, v in privileged.items()} if privileged is not None else {}
        if keys.STAGE in td.keys():  # the env's in-order stage counter
            state["stage"] = td.get(keys.STAGE)
        state["unrecoverable"] = torch.tensor(bool(self.base.unrecoverable()))
        for key in (keys.LATENT, keys.REWARD):  # from the transform chain, when there is one
            if key in td.keys():
                state[key] = td.get(key)
        return td.get(keys.PIXELS), state

    def reset(self, seed: int | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        if seed is not None:
            self.env.set_seed(int(seed))
        return self._observation(self.env.reset())

    def step(self, action: torch.Tensor, goal: int | None = None
             ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        if self._td is None:
            raise RuntimeError("reset() the env before step()")
        td = self._td.exclude(keys.STATE, keys.STAGE, keys.REWARD).clone()
        td.set(keys.ACTION, torch.as_tensor(action, dtype=torch.float32).reshape(-1))
        if goal is not None:  # what ClassifierReward scores the next frame with
            td.set(keys.GOAL_STAGE, torch.tensor([int(goal)], dtype=torch.int64))
        return self._observation(self.env.step(td).get("next"))

    def snapshot(self) -> dict[str, Any]:
        physics = self.base.physics
        model, data = physics.model.ptr, physics.data.ptr
        state = np.empty(mujoco.mj_stateSize(model, _STATE_SPEC))
        mujoco.mj_getState(model, data, state, _STATE_SPEC)
        kind, key, pos, has_gauss, gauss = self.base._rng.get_state()
        return {
            "mj_state": torch.from_numpy(state),
            "stage": int(self.base._stage),
            "steps": int(self.base._steps),
            "model": {name: torch.from_numpy(getattr(model, name).copy())
                      for name in _RANDOMISED_MODEL_FIELDS},
            "rng": [kind, torch.from_numpy(key.astype(np.int64)), int(pos), int(has_gauss),
                    float(gauss)],
            "pixels": None if self._td is None else self._td.get(keys.PIXELS).clone(),
        }

    def restore(self, snapshot: dict[str, Any]) -> None:
        if self._td is None:  # a fresh process: build the episode, then overwrite its state
            self._td = self.env.reset()
        physics = self.base.physics
        for name, value in snapshot.get("model", {}).items():
            getattr(physics.model.ptr, name)[:] = torch.as_tensor(value).numpy()
        if "rng" in snapshot:
            kind, key, pos, has_gauss, gauss = snapshot["rng"]
            key = torch.as_tensor(key).numpy().astype(np.uint32)
            self.base._rng.set_state((kind, key, int(pos), int(has_gauss), float(gauss)))
        state = np.asarray(torch.as_tensor(snapshot["mj_state"]).numpy(), dtype=np.float64)
        mujoco.mj_setState(physics.model.ptr, physics.data.ptr, state, _STATE_SPEC)
        mujoco.mj_forward(physics.model.ptr, physics.data.ptr)
        self.base._stage, self.base._steps = int(snapshot["stage"]), int(snapshot["steps"])
        if snapshot.get("pixels") is not None:
            self._td.set(keys.PIXELS, torch.as_tensor(snapshot["pixels"]))
        self._td = self._td.exclude(keys.LATENT, keys.REWARD)  # stale for the restored frame


class LatentModel(torch.nn.Module):
    """The stage machine's ``Model``: the world model's encoder mean, retrained online."""

    def __init__(
        self, world_model: torch.nn.Module, train_cfg: dict[str, Any], out_dir: str | Path
    ) -> None:
        super().__init__()
        self.world_model = world_model
        self.train_cfg = dict(train_cfg)
        self.out_dir = Path(out_dir)
        self.fits = 0  # seeds each retraining: kept in the state dict for exact resume

    def get_extra_state(self) -> dict[str, int]:
        return {"fits": self.fits}

    def set_extra_state(self, state: dict[str, int]) -> None:
        self.fits = int(state.get("fits", 0))

    @torch.no_grad()
    def encode(self, pixels: torch.Tensor) -> torch.Tensor:
        self.world_model.eval()
        return self.world_model.encode(pixels)[0]

    def fit(self, frames: TensorDict, steps: int) -> None:
        """Fine-tune for ``steps`` gradient steps on the pre-training + online frames."""
        from avid_rl.world_model.train import train_world_model

        if steps <= 0:
            return
        self.fits += 1
        cfg = {
            **self.train_cfg,
            "steps": int(steps),
            "resume": False,
            "pictures": False,
            "checkpoint_every": int(steps),
            "seed": int(self.train_cfg.get("seed", 0)) + self.fits,
            # the dynamics refit, if on, in proportion to the pre-training's ELBO steps
            "refit_steps": round(int(self.train_cfg.get("refit_steps", 0)) * int(steps)
                                 / max(1, int(self.train_cfg.get("steps", 1)))),
        }
        data = frames.select(*keys.model_columns(frames))
        self.world_model.train()
        train_world_model(
            self.world_model, FrameDataset(data.to_tensordict()), cfg, self.out_dir / "retrain"
        )
        self.world_model.eval()


class LatentPlanner:
    """The stage machine's ``Planner`` over any ``planner=`` module (cem, torchrl_cem, random)."""

    def __init__(self, planner: Any) -> None:
        self.planner = planner

    def reset(self) -> None:
        self.planner.reset()

    def reseed(self, seed: int) -> None:
        reseed_if_able(self.planner, seed)

    def rng_state(self) -> torch.Tensor | None:
        return self.planner.rng_state() if hasattr(self.planner, "rng_state") else None

    def set_rng_state(self, state: torch.Tensor | None) -> None:
        if hasattr(self.planner, "set_rng_state"):
            self.planner.set_rng_state(state)

    def observe_fingers(self, shut: bool) -> None:
        """The robot's finger reading, for a planner that holds its grip against it."""
        if hasattr(self.planner, "observe_fingers"):
            self.planner.observe_fingers(shut)

    @torch.no_grad()
    def plan(self, latent: torch.Tensor, reward_fn: RewardFn) -> torch.Tensor:
        self.planner.reward_fn = reward_fn
        return self.planner.act(latent.reshape(1, -1)).reshape(-1)


def robot_env(cfg: DictConfig, seed: int, world_model: torch.nn.Module | None = None,
              classifiers: torch.nn.Module | None = None) -> SimRobot:
    """The robot the stage machine drives: ``TransformedEnv(AvidEnv, Compose(LatentEncode,
    ClassifierReward))`` when the (trained) world model and classifiers are given, so every
    observation carries its latent and, on a step, ``reward = log C_goal``; the bare
    :class:`AvidEnv` otherwise. The transforms hold the very modules Algorithm 1 retrains,
    so they always encode and score with the current weights.
    """
    from avid_rl.world_model.transforms import ClassifierReward, LatentEncode

    env = make_env(cfg, "robot", seed=int(seed))
    if world_model is None:
        return SimRobot(env)
    chain = [LatentEncode(world_model)]
    if classifiers is not None:
        chain.append(ClassifierReward(classifiers))
    return SimRobot(TransformedEnv(env, Compose(*chain)))


def build_world_model(cfg: DictConfig) -> torch.nn.Module:
    """The untrained world model of ``cfg.world_model.build``."""
    return instantiate(cfg.world_model.build)


def build_classifiers(cfg: DictConfig) -> torch.nn.Module:
    """The untrained stage classifiers of ``cfg.classifier.build``."""
    return instantiate(cfg.classifier.build)


def planner_config(cfg: DictConfig, overrides: dict[str, Any] | None = None) -> DictConfig:
    """``cfg.planner`` with ``overrides`` (e.g. ``algorithm.eval.planner``'s set values) in
    place of its settings; a key it does not have is an error that names it."""
    if not overrides:
        return cfg.planner
    unknown = sorted(set(overrides) - set(cfg.planner) - {"_target_"})
    if unknown:
        raise ValueError(f"planner settings {unknown} are not settings of planner="
                         f"{OmegaConf.select(cfg, 'planner._target_')} (it has: "
                         f"{sorted(k for k in cfg.planner if not k.startswith('_'))})")
    return OmegaConf.merge(cfg.planner, overrides)


def build_planner(cfg: DictConfig, world_model: torch.nn.Module,
                  overrides: dict[str, Any] | None = None) -> LatentPlanner:
    """``cfg.planner`` (with :func:`planner_config`'s ``overrides``) is partial: the model
    comes now, the reward at every call."""

    def no_reward(latent: torch.Tensor) -> torch.Tensor:
        return torch.zeros(latent.shape[:-1])

    made = instantiate(planner_config(cfg, overrides))
    return LatentPlanner(made(model=world_model, reward_fn=no_reward))


def build_eval_planner(cfg: DictConfig, world_model: torch.nn.Module) -> LatentPlanner:
    """The planner of AVID's evaluation: ``cfg.planner`` with ``algorithm.eval.planner``."""
    return build_planner(cfg, world_model, algorithm_cfg(cfg).eval.planner_overrides())


def eval_planner_settings(cfg: DictConfig) -> dict[str, Any]:
    """The evaluation planner's settings, resolved (for ``eval.json``)."""
    merged = planner_config(cfg, algorithm_cfg(cfg).eval.planner_overrides())
    return {k: v for k, v in to_plain(merged).items() if not k.startswith("_")}


def algorithm_cfg(cfg: DictConfig) -> Any:
    """Algorithm 1's settings (``cfg.algorithm``) as an ``AlgorithmConfig``."""
    return instantiate(cfg.algorithm, _convert_="all")


def to_plain(cfg: DictConfig | Any) -> Any:
    """``cfg`` resolved to plain Python containers (dicts, lists, scalars) if it is a
    ``DictConfig``; anything else is returned as it is."""
    return OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else cfg
