"""A tiny synthetic robot: a square moved by actions, for tests, docs and benchmarks.

It stands in for the simulator (built elsewhere) wherever the world model only needs
frames with actions: ``action[:2]`` moves the square (``step_px`` pixels per unit),
``action[3] > 0`` ("grip") paints it red instead of blue, ``action[2]`` does nothing.
``stage`` is 1 while the square's centre is in the right half of the image, else 0.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from avid_rl import keys
from avid_rl.data.storage import FrameDataset


def render_squares(xy: torch.Tensor, red: torch.Tensor, image_size: int, side: int
                   ) -> torch.Tensor:
    """uint8 ``[N, H, W, 3]`` grey images with a ``side``-pixel square at top-left ``xy``."""
    n = xy.shape[0]
    img = torch.full((n, image_size, image_size, 3), 40, dtype=torch.uint8)
    ar = torch.arange(image_size)
    x0, y0 = xy[:, 0:1].round().long(), xy[:, 1:2].round().long()
    in_x = (ar >= x0) & (ar < x0 + side)  # [N, W]
    in_y = (ar >= y0) & (ar < y0 + side)  # [N, H]
    mask = in_y[:, :, None] & in_x[:, None, :]  # [N, H, W]
    colour = torch.where(red[:, None], torch.tensor([220, 40, 40]), torch.tensor([40, 80, 230]))
    img[mask] = colour[:, None, None, :].expand(n, image_size, image_size, 3)[mask].to(torch.uint8)
    return img


def moving_square_dataset(num_episodes: int = 8, length: int = 16, image_size: int = 64,
                          side: int | None = None, step_px: float = 4.0, seed: int = 0
                          ) -> FrameDataset:
    """Random-action episodes of the moving square as a :class:`FrameDataset`."""
    if num_episodes < 1 or length < 2:
        raise ValueError(f"need num_episodes >= 1 and length >= 2, got {num_episodes}, {length}")
    side = side or max(4, image_size // 6)
    g = torch.Generator().manual_seed(seed)
    hi = image_size - side
    frames = []
    for ep in range(num_episodes):
        xy = torch.rand(2, generator=g) * hi
        actions = torch.rand(length, 4, generator=g) * 2 - 1
        actions[-1] = 0
        pos, red = [], []
        grip = False
        for t in range(length):
            pos.append(xy.clone())
            red.append(grip)
            xy = (xy + step_px * actions[t, :2]).clamp(0, hi)
            grip = bool(actions[t, 3] > 0)
        pos_t = torch.stack(pos)
        red_t = torch.tensor(red)
        centre_x = pos_t[:, 0] + side / 2
        frames.append(TensorDict({
            keys.PIXELS: render_squares(pos_t, red_t, image_size, side),
            keys.ACTION: actions.float(),
            keys.EPISODE: torch.full((length,), ep, dtype=torch.int64),
            keys.STEP: torch.arange(length),
            keys.STAGE: (centre_x > image_size / 2).long(),
            keys.INSTRUCTION: torch.full((length,), -1, dtype=torch.int64),
            keys.STATE: TensorDict({"xy": pos_t.float(), "red": red_t}, batch_size=[length]),
        }, batch_size=[length]))
    return FrameDataset(torch.cat(frames), meta={"kind": "moving_square", "seed": seed})
