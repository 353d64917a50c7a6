"""Pictures of a frame dataset: a PNG grid of episodes and a GIF of the first few."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch
from tensordict import TensorDict

from avid_rl import keys
from avid_rl.data.storage import episode_bounds


def image_grid(images: np.ndarray, pad: int = 1) -> np.ndarray:
    """Tile uint8 images ``[rows, cols, H, W, 3]`` into one uint8 picture with white gaps."""
    rows, cols, h, w, c = images.shape
    grid = np.full((rows * (h + pad) + pad, cols * (w + pad) + pad, c), 255, dtype=np.uint8)
    for r in range(rows):
        for k in range(cols):
            y, x = pad + r * (h + pad), pad + k * (w + pad)
            grid[y : y + h, x : x + w] = images[r, k]
    return grid


def episode_strips(frames: TensorDict, max_episodes: int = 6, columns: int = 10) -> np.ndarray:
    """``[rows, columns, H, W, 3]``: evenly spaced frames of the first episodes."""
    pixels = frames.get(keys.PIXELS)
    strips = []
    for start, stop in episode_bounds(frames.get(keys.EPISODE))[:max_episodes]:
        idx = torch.linspace(start, stop - 1, columns).round().long()
        strips.append(pixels[idx].numpy())
    return np.stack(strips)


def save_previews(
    frames: TensorDict,
    out_dir: str | Path,
    title: str = "dataset",
    gif_episodes: int = 3,
    scale: int = 2,
) -> dict[str, Path]:
    """Write ``preview.png`` (an episode grid) and ``preview.gif`` next to a dataset."""
    out_dir = Path(out_dir)
    grid = image_grid(episode_strips(frames))
    grid = grid.repeat(scale, 0).repeat(scale, 1)
    png = out_dir / "preview.png"
    iio.imwrite(png, grid)
    bounds = episode_bounds(frames.get(keys.EPISODE))[:gif_episodes]
    pixels = frames.get(keys.PIXELS)
    video = np.concatenate([pixels[a:b].numpy() for a, b in bounds])
    video = video.repeat(scale, 1).repeat(scale, 2)
    gif = out_dir / "preview.gif"
    iio.imwrite(gif, video, duration=80, loop=0)
    return {"png": png, "gif": gif}
