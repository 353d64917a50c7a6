"""Image helpers shared by components on different floors (translation, classifiers)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def random_shift(x: torch.Tensor, shift: int, generator: torch.Generator) -> torch.Tensor:
    """Shift each image of ``x`` ``[B, C, H, W]`` by up to ``shift`` pixels on each axis.

    Replicate-pad by ``shift``, then crop at an offset drawn uniformly from
    ``[0, 2 * shift]`` per image and axis (DrQ's augmentation): the borders repeat the
    edge, so no black frame appears. The draws come from ``generator`` (a resumed run
    continues the same stream). ``shift=0`` returns ``x`` itself. Any dtype: uint8 pixels
    come back uint8, unchanged in value.
    """
    if shift <= 0:
        return x
    b, _, h, w = x.shape
    padded = F.pad(x.float() if not x.is_floating_point() else x, (shift,) * 4,
                   mode="replicate").to(x.dtype)
    offs = torch.randint(0, 2 * shift + 1, (b, 2), generator=generator).to(x.device)
    rows = (offs[:, 0:1] + torch.arange(h, device=x.device))[:, None, :, None]
    cols = (offs[:, 1:2] + torch.arange(w, device=x.device))[:, None, None, :]
    batch = torch.arange(b, device=x.device)[:, None, None, None]
    chans = torch.arange(x.shape[1], device=x.device)[None, :, None, None]
    return padded[batch, chans, rows, cols]
