"""Frame datasets: flat TensorDicts of frames [N] memory-mapped on disk.

One layout serves every dataset (human demos, random human/robot data, robot demos,
online data): frames ``[N]`` with keys from :mod:`avid_rl.keys` — ``pixels`` uint8
``[N, H, W, 3]``, ``action`` float32 ``[N, 4]`` (the action taken *at* that frame; zeros
on an episode's last frame and for human data), ``episode`` / ``step`` int64 ``[N]``,
``stage`` int64 ``[N]``, ``instruction`` int64 ``[N]`` and privileged ``state`` entries.
Episodes are contiguous, so TorchRL's ``SliceSampler(traj_key="episode")`` cuts
sequences from them. ``meta.json`` beside the memmap keeps the config and seeds.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer, SliceSampler

from avid_rl import keys

FRAMES_DIR = "frames"
META_FILE = "meta.json"


def check_writable(path: str | os.PathLike) -> Path:
    """Fail early, naming the folder, if ``path`` cannot be created or written."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write_probe"
        probe.write_text("ok")
        probe.unlink()
    except OSError as err:
        raise PermissionError(f"output folder {str(path)!r} is not writable: {err}") from err
    return path


def save_frames(path: str | os.PathLike, frames: TensorDict, meta: dict[str, Any]) -> Path:
    """Write ``frames`` as a memmap TensorDict and ``meta`` as JSON, atomically.

    The data goes to a temporary sibling folder first and is renamed into place, so an
    interrupted save never leaves a half-written dataset where a complete one is expected.
    """
    path = Path(path)
    check_writable(path.parent)
    if frames.batch_dims != 1:
        raise ValueError(f"frames must be flat [N], got batch size {tuple(frames.batch_size)}")
    pixels = frames.get(keys.PIXELS)
    if pixels.dtype != torch.uint8:
        raise TypeError(f"pixels must be stored as uint8, got {pixels.dtype}")
    tmp = path.with_name(path.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    frames.memmap(tmp / FRAMES_DIR)
    (tmp / META_FILE).write_text(json.dumps(meta, indent=2, default=str))
    if path.exists():
        shutil.rmtree(path)
    tmp.rename(path)
    return path


def load_frames(path: str | os.PathLike) -> tuple[TensorDict, dict[str, Any]]:
    """Load a dataset written by :func:`save_frames` (memory-mapped, nothing copied)."""
    path = Path(path)
    if not (path / FRAMES_DIR).is_dir() or not (path / META_FILE).is_file():
        raise FileNotFoundError(
            f"no frame dataset at {str(path)!r} (expected frames/ and meta.json)"
        )
    frames = TensorDict.load_memmap(path / FRAMES_DIR)
    meta = json.loads((path / META_FILE).read_text())
    return frames, meta


def episode_bounds(episode: torch.Tensor) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the contiguous episodes in a flat ``episode`` column."""
    change = torch.nonzero(episode[1:] != episode[:-1]).flatten() + 1
    starts = [0, *change.tolist()]
    stops = [*change.tolist(), episode.numel()]
    return list(zip(starts, stops, strict=True))


@dataclass
class FrameDataset:
    """A growing in-memory view over frames, with a sequence sampler for model training."""

    frames: TensorDict
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def load(cls, path: str | os.PathLike) -> FrameDataset:
        frames, meta = load_frames(path)
        return cls(frames, meta)

    def __len__(self) -> int:
        return self.frames.shape[0]

    def extend(self, more: TensorDict) -> None:
        """Append frames; episode ids of ``more`` are shifted to stay unique."""
        if len(self) and more.shape[0]:
            offset = (
                int(self.frames.get(keys.EPISODE).max()) + 1 - int(more.get(keys.EPISODE).min())
            )
            more = more.clone()
            more.set(keys.EPISODE, more.get(keys.EPISODE) + offset)
        self.frames = torch.cat(
            [self.frames.to_tensordict(), more.select(*self.frames.keys(True, True))]
        )

    def sequence_buffer(
        self, slice_len: int, batch_size: int, generator: torch.Generator | None = None
    ) -> ReplayBuffer:
        """TorchRL buffer drawing ``batch_size // slice_len`` slices of ``slice_len`` frames."""
        storage = LazyTensorStorage(len(self))
        sampler = SliceSampler(slice_len=slice_len, traj_key=keys.EPISODE, strict_length=True)
        rb = ReplayBuffer(
            storage=storage, sampler=sampler, batch_size=batch_size, generator=generator
        )
        rb.extend(self.frames.to_tensordict())
        return rb
