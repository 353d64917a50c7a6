"""The ``translator`` Hydra group: CycleGAN (learned), identity (lower bound), oracle (upper bound).

Every translator maps uint8 ``[B, H, W, 3]`` human images to uint8 robot images. The oracle
is special: a simulator can render the robot in the very state a human frame shows, so it
needs the frames' recorded ``paired_state`` rather than their pixels (``translate_frames``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs.transforms import Transform

from avid_rl import keys


class IdentityTranslator(nn.Module):
    """No translation (the human images themselves): the lower-bound ablation."""

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        if pixels.dtype != torch.uint8:
            raise TypeError(f"pixels must be uint8, got {pixels.dtype}")
        return pixels.clone()


PAIRED_STATE = keys.PAIRED_STATE  # per-frame robot state for the oracle (see OracleTranslator)


def paired_state(human_env: Any) -> dict[str, np.ndarray]:
    """What the oracle needs to re-render a human frame as the robot: call it while recording.

    :func:`avid_rl.sim.paired.paired_state` (imported on call, so importing the translators
    does not load the simulator): float32 arrays to store per frame under ``paired_state``.
    """
    from avid_rl.sim.paired import paired_state as read

    return read(human_env)


class OracleTranslator(nn.Module):
    """Perfect translation: the robot rendered in each human frame's simulator state.

    A simulator can put the Sawyer's gripper where the human hand is and copy every object
    state (``avid_rl.sim.paired``); this is the upper-bound ablation and the target of the
    fidelity metric. It reads the frames' ``paired_state`` entries (recorded with
    :func:`paired_state` during collection), not their pixels: use
    :meth:`translate_frames`, or construct it with ``state=`` (the ``paired_state``
    TensorDict ``[N]`` of one human episode) and call it on that episode's ``N`` images.
    The robot env (``avid_rl.sim.make_composer_env(task, "robot", ...)``) is built lazily on
    first use, so importing this module never needs MuJoCo.
    """

    def __init__(self, task: str, image_size: int = 64, state: TensorDictBase | None = None,
                 setting: str = "default", state_key: str = PAIRED_STATE,
                 sim: Mapping[str, Any] | None = None, **env_kwargs: Any) -> None:
        super().__init__()
        self.task, self.image_size, self.setting = task, int(image_size), setting
        # ``sim`` is the task's ``task.sim`` section (camera probes, cup spread, ...): the
        # renders must come from the camera the robot's own observations come from
        self.state_key, self.env_kwargs = state_key, {**dict(sim or {}), **env_kwargs}
        self.state = state
        self._robot_env: Any = None
        self._cache: torch.Tensor | None = None

    def _env(self) -> Any:
        if self._robot_env is None:
            try:
                from avid_rl.sim import make_composer_env
            except ImportError as err:
                raise ImportError(f"the oracle translator needs the simulator (avid_rl.sim): "
                                  f"{err}") from err
            self._robot_env = make_composer_env(self.task, embodiment="robot",
                                                setting=self.setting,
                                                image_size=self.image_size, **self.env_kwargs)
            self._robot_env.reset()
        return self._robot_env

    def render_states(self, state: TensorDictBase) -> torch.Tensor:
        """uint8 ``[N, H, W, 3]``: the robot env rendered in each of ``N`` paired states."""
        from avid_rl.sim.paired import apply_robot_state

        env = self._env()
        flat = state.reshape(-1)
        out = []
        for i in range(flat.shape[0]):
            entry = {k: v.detach().cpu().double().numpy()
                     for k, v in flat[i].items(include_nested=False, leaves_only=True)}
            apply_robot_state(env, entry)
            out.append(torch.from_numpy(np.ascontiguousarray(env.task.camera.render(env.physics))))
        if not out:
            return torch.zeros(0, self.image_size, self.image_size, 3, dtype=torch.uint8)
        return torch.stack(out).reshape(*state.shape, *out[0].shape)

    def translate_frames(self, frames: TensorDictBase) -> torch.Tensor:
        """Paired robot renders for flat human frames carrying ``paired_state``."""
        state = frames.get(self.state_key, None)
        if state is None:
            raise KeyError(f"oracle translation needs the frames' {self.state_key!r} entries "
                           "(recorded with avid_rl.translation.paired_state during simulated "
                           "collection; real videos have none: use translator=cyclegan)")
        return self.render_states(state)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        if self.state is None:
            raise RuntimeError("OracleTranslator renders from simulator state, not pixels: "
                               f"construct it with state=frames[{self.state_key!r}] or call "
                               "translate_frames(frames)")
        if pixels.shape[0] != self.state.shape[0]:
            raise ValueError(f"OracleTranslator was built for {self.state.shape[0]} frames, "
                             f"got {pixels.shape[0]} images")
        if self._cache is None:
            self._cache = self.render_states(self.state)
        return self._cache.clone().to(pixels.device)


def apply_translator(translate: Callable | Transform, frames: TensorDictBase,
                     batch_size: int = 256) -> torch.Tensor:
    """Translated uint8 pixels ``[N, H, W, 3]`` of flat ``frames`` with any kind of translator.

    Accepts a translator module/callable on pixels, a ``CycleGANTranslate`` (or any
    ``Transform`` writing ``pixels``) and the oracle (which reads the frames' state).
    """
    if hasattr(translate, "translate_frames"):
        return translate.translate_frames(frames)
    if isinstance(translate, Transform):
        out = translate(frames.select(*translate.in_keys).clone())
        return out.get(translate.out_keys[0])
    pixels = frames.get(keys.PIXELS)
    with torch.no_grad():
        outs = [translate(chunk) for chunk in pixels.split(batch_size)]
    return torch.cat(outs, 0) if outs else pixels.clone()


def build_translator(cfg: Any) -> nn.Module:
    """A translator from a ``translator`` group config (``conf/translator/*.yaml``).

    ``cyclegan`` with ``checkpoint`` set loads the trained network; without it, returns the
    untrained network ``build`` describes (train it with ``train_cyclegan``). ``identity`` and
    ``oracle`` instantiate their ``build._target_``.
    """
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = OmegaConf.create(cfg) if isinstance(cfg, Mapping) else cfg
    name = cfg.get("name")
    if name is None or "build" not in cfg:
        raise ValueError(f"translator config needs 'name' and 'build', got keys {list(cfg)}")
    if name == "cyclegan" and cfg.get("checkpoint"):
        from avid_rl.translation.train import load_translator

        return load_translator(cfg.checkpoint)
    module = instantiate(cfg.build)
    if not callable(module):
        raise TypeError(f"translator {name!r} built {type(module).__name__}, not a callable")
    return module
