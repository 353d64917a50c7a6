"""``CycleGANTranslate``: a TorchRL transform that runs a translator on pixel observations.

Inside a ``TransformedEnv`` it translates the observation on ``reset`` (via ``_reset``) and
on every ``step`` (via ``_call``); on stored data (a flat frame TensorDict, a video
``[T, ...]`` or a replay-buffer sample) ``transform(td)`` does the same through ``forward``.
Any translator works: an ``nn.Module`` or callable mapping uint8 ``[B, H, W, 3]`` to uint8
``[B, H, W, 3]`` (``CycleGAN``, ``IdentityTranslator``, ...). Translation runs without
gradients, in chunks of ``batch_size`` frames, on the translator's device, and the result
goes back to the device the input came from.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.envs.transforms import Transform

from avid_rl import keys


def _translator_device(translator: Callable) -> torch.device | None:
    if isinstance(translator, nn.Module):
        for p in translator.parameters():
            return p.device
        for b in translator.buffers():
            return b.device
    return None


class CycleGANTranslate(Transform):
    """Translate human-domain uint8 pixels to the robot domain (``pixels`` -> ``pixels`` default).

    ``out_keys`` may name new keys (e.g. ``["robot_pixels"]``) to keep the original image;
    the observation spec then gains a copy of the input key's spec (uint8, same shape and
    bounds) under each new key.
    """

    def __init__(self, translator: Callable[[torch.Tensor], torch.Tensor],
                 in_keys: Sequence | None = None, out_keys: Sequence | None = None,
                 batch_size: int = 256) -> None:
        in_keys = list(in_keys) if in_keys is not None else [keys.PIXELS]
        out_keys = list(out_keys) if out_keys is not None else list(in_keys)
        if len(in_keys) != len(out_keys):
            raise ValueError(f"in_keys {in_keys} and out_keys {out_keys} differ in length")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        if not callable(translator):
            raise TypeError(f"translator must be callable, got {type(translator).__name__}")
        self.translator = translator
        self.batch_size = int(batch_size)

    @torch.no_grad()
    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.dtype != torch.uint8 or obs.ndim < 3 or obs.shape[-1] != 3:
            raise ValueError(f"CycleGANTranslate expects uint8 [..., H, W, 3] pixels, got "
                             f"{obs.dtype} {tuple(obs.shape)}")
        lead, hwc = obs.shape[:-3], obs.shape[-3:]
        flat = obs.reshape(-1, *hwc)
        if flat.shape[0] == 0:
            return obs.clone()
        device = _translator_device(self.translator)
        outs = []
        for chunk in flat.split(self.batch_size):
            src = chunk.to(device) if device is not None else chunk
            out = self.translator(src)
            if out.dtype != torch.uint8 or tuple(out.shape) != tuple(chunk.shape):
                raise ValueError(f"translator returned {out.dtype} {tuple(out.shape)}; expected "
                                 f"uint8 {tuple(chunk.shape)}")
            outs.append(out.to(obs.device))
        return torch.cat(outs, 0).reshape(*lead, *hwc)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
               ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: TensorSpec) -> TensorSpec:
        if not isinstance(observation_spec, Composite):
            raise TypeError("CycleGANTranslate needs a Composite observation spec")
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            spec = observation_spec.get(in_key, None)
            if spec is None:
                raise KeyError(f"CycleGANTranslate: observation spec has no {in_key!r}")
            if spec.dtype != torch.uint8:
                raise ValueError(f"CycleGANTranslate: {in_key!r} spec is {spec.dtype}, "
                                 "expected uint8 pixels")
            if out_key != in_key:
                observation_spec.set(out_key, spec.clone())
        return observation_spec

    def __repr__(self) -> str:
        name = type(self.translator).__name__
        return (f"{type(self).__name__}(translator={name}, in_keys={self.in_keys}, "
                f"out_keys={self.out_keys})")
