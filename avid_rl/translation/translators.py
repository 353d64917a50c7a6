"""The ``translator`` Hydra group: CycleGAN (learned), identity (lower bound), oracle (upper bound).

Every translator maps uint8 ``[B, H, W, 3]`` human images to uint8 robot images. The oracle
is special: a simulator can render the robot in the very state a human frame shows, so it
needs the frames' privileged ``state`` rather than their pixels (``translate_frames``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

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


class OracleTranslator(nn.Module):
    """Perfect translation: the robot rendered in each human frame's simulator state.

    Calls ``avid_rl.sim.paired.render_paired(task, state, image_size=..., **render_kwargs)``
    (imported lazily, so this module works without the simulator). ``state`` is the
    privileged ``state`` sub-TensorDict ``[N]`` of the human frames; it may be given at
    construction (then ``forward(pixels)`` returns the renders of those N states, in order)
    or per call through :meth:`translate_frames`.
    """

    def __init__(self, task: str, image_size: int = 64, state: TensorDictBase | None = None,
                 **render_kwargs: Any) -> None:
        super().__init__()
        self.task, self.image_size, self.render_kwargs = task, int(image_size), render_kwargs
        self.state = state
        self._cache: torch.Tensor | None = None

    def _render(self, state: TensorDictBase) -> torch.Tensor:
        try:
            from avid_rl.sim.paired import render_paired
        except ImportError as err:
            raise ImportError("the oracle translator needs avid_rl.sim.paired.render_paired "
                              f"(the simulator's paired renderer): {err}") from err
        out = render_paired(self.task, state, image_size=self.image_size, **self.render_kwargs)
        out = torch.as_tensor(out)
        if out.dtype != torch.uint8 or out.shape[0] != state.shape[0]:
            raise ValueError(f"render_paired returned {out.dtype} {tuple(out.shape)} for "
                             f"{state.shape[0]} states; expected uint8 [N, H, W, 3]")
        return out

    def translate_frames(self, frames: TensorDictBase) -> torch.Tensor:
        """Paired robot renders for flat human frames carrying privileged ``state``."""
        state = frames.get(keys.STATE, None)
        if state is None:
            raise KeyError("oracle translation needs the frames' privileged 'state' "
                           "(real videos have none: use translator=cyclegan or identity)")
        return self._render(state)

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        if self.state is None:
            raise RuntimeError("OracleTranslator renders from simulator state, not pixels: "
                               "construct it with state=frames['state'] or call "
                               "translate_frames(frames)")
        if pixels.shape[0] != self.state.shape[0]:
            raise ValueError(f"OracleTranslator was built for {self.state.shape[0]} frames, "
                             f"got {pixels.shape[0]} images")
        if self._cache is None:
            self._cache = self._render(self.state)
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
