"""Ingest real human videos into a frame dataset shaped like simulated human demos.

The user gives a folder of videos (mp4/mov/avi/mkv/webm through imageio's ffmpeg plugin,
gif, or sub-folders of frame images) and, per video, the time steps ``[t_1, ..., t_S]`` at
which each stage is completed (paper §III-A: the user picks the instruction frames). Each
video becomes one episode of the dataset layout of :mod:`avid_rl.data.storage`: frames
centre-cropped to a square and resized to the model size, ``action`` zeros,
``instruction`` 0 on the first frame and i on frame t_i (else -1), ``stage`` the last
instruction passed so far. Real footage has no privileged ``state``.

Ingestion is incremental: the dataset is saved (atomically) after every video, videos
already in an existing output are skipped, and an unreadable file raises an error naming
it while every video ingested before it stays on disk.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tqdm.auto import tqdm

from avid_rl import keys
from avid_rl.data.storage import load_frames, save_frames

VIDEO_EXTS = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v")
GIF_EXTS = (".gif",)
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".webp")


class VideoReadError(ValueError):
    """A video (or frame folder) could not be read; the message names the file."""


def _natural_key(name: str) -> list[Any]:
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", name)]


def _as_rgb(frame: np.ndarray) -> np.ndarray:
    if frame.ndim == 2:
        frame = np.repeat(frame[..., None], 3, axis=-1)
    if frame.ndim != 3 or frame.shape[-1] not in (3, 4):
        raise ValueError(f"unexpected frame shape {frame.shape}")
    frame = frame[..., :3]
    if frame.dtype != np.uint8:
        if np.issubdtype(frame.dtype, np.floating) and frame.max() <= 1.0:
            frame = frame * 255.0
        frame = np.clip(frame, 0, 255).astype(np.uint8)
    return frame


def _read_media(iio: Any, path: Path) -> np.ndarray:
    """Decode a video / gif; a file that is not one gets our words, not the decoder's."""
    try:
        return np.asarray(iio.imread(path, index=None))
    except (OSError, RuntimeError, IndexError, KeyError, ValueError) as err:
        raise ValueError(f"not a readable {path.suffix.lstrip('.')} video (the decoder "
                         f"could not open it: {type(err).__name__})") from err


def read_video(path: str | os.PathLike) -> torch.Tensor:
    """All frames of a video file, gif or frame folder as uint8 ``[T, H, W, 3]``."""
    import imageio.v3 as iio

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"video {str(path)!r} does not exist")
    try:
        if path.is_dir():
            files = sorted((p for p in path.iterdir() if p.suffix.lower() in IMAGE_EXTS),
                           key=lambda p: _natural_key(p.name))
            if not files:
                raise ValueError(f"no image files ({', '.join(IMAGE_EXTS)}) in the folder")
            frames = [_as_rgb(np.asarray(iio.imread(f))) for f in files]
            sizes = [f.shape[:2] for f in frames]
            odd = [files[i].name for i, size in enumerate(sizes) if size != sizes[0]]
            if odd:
                shown = ", ".join(odd[:5]) + (f" and {len(odd) - 5} more" if len(odd) > 5 else "")
                raise ValueError(f"frame images differ in size: {files[0].name} is "
                                 f"{sizes[0][1]}x{sizes[0][0]} but {shown} "
                                 f"{'is' if len(odd) == 1 else 'are'} not")
            arr = np.stack(frames)
        elif path.suffix.lower() in VIDEO_EXTS + GIF_EXTS:
            if path.stat().st_size == 0:
                raise ValueError("the file is empty (0 bytes)")
            arr = _read_media(iio, path)
            if arr.ndim == 3 and path.suffix.lower() in GIF_EXTS:
                arr = arr[None]
            arr = np.stack([_as_rgb(f) for f in arr])
        else:
            raise ValueError(f"unsupported file type {path.suffix!r}; expected one of "
                             f"{VIDEO_EXTS + GIF_EXTS} or a folder of images")
    except (OSError, ValueError, RuntimeError, IndexError, KeyError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise VideoReadError(f"cannot read video {str(path)!r}: {first}") from err
    if arr.shape[0] == 0:
        raise VideoReadError(f"cannot read video {str(path)!r}: it has no frames")
    return torch.from_numpy(np.ascontiguousarray(arr))


def fit_frames(frames: torch.Tensor, image_size: int) -> torch.Tensor:
    """Centre-crop uint8 ``[T, H, W, 3]`` to a square and resize (antialiased) to the size."""
    _, h, w, _ = frames.shape
    side = min(h, w)
    top, left = (h - side) // 2, (w - side) // 2
    sq = frames[:, top:top + side, left:left + side]
    if side == image_size:
        return sq.contiguous()
    x = sq.permute(0, 3, 1, 2).float()
    x = F.interpolate(x, size=(image_size, image_size), mode="bilinear",
                      antialias=side > image_size, align_corners=False)
    return x.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous()


def load_stage_steps(stages: Mapping[str, Sequence[int]] | str | os.PathLike
                     ) -> dict[str, list[int]]:
    """The ``filename -> [t_1..t_S]`` mapping, given directly or as a YAML/JSON file."""
    if isinstance(stages, str | os.PathLike):
        path = Path(stages)
        if not path.is_file():
            raise FileNotFoundError(f"stage time-step file {str(path)!r} does not exist")
        text = path.read_text()
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
        if not isinstance(data, Mapping):
            raise ValueError(f"{str(path)!r} must map video file names to lists of time steps")
        stages = data
    out = {}
    for name, steps in stages.items():
        if isinstance(steps, str | bytes) or not isinstance(steps, Sequence):
            raise ValueError(f"stage time steps for {name!r} must be a list of ints, got {steps!r}")
        try:
            out[str(name)] = [int(t) for t in steps]
        except (TypeError, ValueError) as err:
            raise ValueError(f"stage time steps for {name!r} must be ints, got {steps!r}") from err
    if not out:
        raise ValueError("no videos listed in the stage time steps")
    return out


def episode_frames(pixels: torch.Tensor, stage_steps: Sequence[int], episode: int, name: str
                   ) -> TensorDict:
    """One demo episode in the storage layout from its pixels and stage time steps."""
    t = pixels.shape[0]
    steps = list(stage_steps)
    if not steps:
        raise ValueError(f"{name}: no stage time steps given")
    if any(b <= a for a, b in zip([0, *steps], steps, strict=False)):
        raise ValueError(f"{name}: stage time steps {steps} must be strictly increasing and > 0 "
                         "(frame 0 is the initial-state instruction)")
    if steps[-1] >= t:
        raise ValueError(f"{name}: stage time step {steps[-1]} is past the video's last frame "
                         f"({t} frames)")
    instruction = torch.full((t,), -1, dtype=torch.int64)
    instruction[0] = 0
    stage = torch.zeros(t, dtype=torch.int64)
    for i, ti in enumerate(steps, start=1):
        instruction[ti] = i
        stage[ti:] = i
    return TensorDict({
        keys.PIXELS: pixels,
        keys.ACTION: torch.zeros(t, 4, dtype=torch.float32),
        keys.EPISODE: torch.full((t,), episode, dtype=torch.int64),
        keys.STEP: torch.arange(t, dtype=torch.int64),
        keys.STAGE: stage,
        keys.INSTRUCTION: instruction,
    }, batch_size=[t])


def ingest_videos(folder: str | os.PathLike,
                  stages: Mapping[str, Sequence[int]] | str | os.PathLike,
                  out: str | os.PathLike, image_size: int = 64, overwrite: bool = False,
                  progress: bool = True) -> TensorDict:
    """Turn the listed videos in ``folder`` into a human-demo frame dataset at ``out``.

    ``stages`` maps each video's file (or frame-folder) name, relative to ``folder``, to its
    stage time steps. Returns the frames written. Videos already recorded in an existing
    ``out`` are kept and skipped unless ``overwrite``.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"video folder {str(folder)!r} does not exist")
    steps = load_stage_steps(stages)
    lengths = {len(v) for v in steps.values()}
    if len(lengths) != 1:
        per = {k: len(v) for k, v in steps.items()}
        raise ValueError(f"every video needs the same number of stage time steps, got {per}")
    num_stages = lengths.pop()
    missing = [name for name in steps if not (folder / name).exists()]
    if missing:
        raise FileNotFoundError(f"listed videos not found in {str(folder)!r}: {missing}")

    out = Path(out)
    frames: TensorDict | None = None
    meta: dict[str, Any] = {"source": "video", "folder": str(folder), "image_size": image_size,
                            "num_stages": num_stages, "videos": []}
    if out.exists() and not overwrite:
        old, old_meta = load_frames(out)
        if old_meta.get("source") != "video":
            raise ValueError(f"{str(out)!r} holds a dataset not made from videos; pick another "
                             "output or pass overwrite=True")
        if old_meta.get("image_size") != image_size or old_meta.get("num_stages") != num_stages:
            raise ValueError(f"{str(out)!r} was ingested with image_size="
                             f"{old_meta.get('image_size')}, num_stages="
                             f"{old_meta.get('num_stages')}; asked for {image_size}, {num_stages}")
        frames, meta = old.to_tensordict(), old_meta
    done = {v["file"] for v in meta["videos"]}
    todo = [name for name in steps if name not in done]
    next_episode = int(frames.get(keys.EPISODE).max()) + 1 if frames is not None else 0
    for name in tqdm(todo, desc="ingest videos", disable=not progress):
        path = folder / name
        try:
            pixels = fit_frames(read_video(path), image_size)
            ep = episode_frames(pixels, steps[name], next_episode, str(path))
        except (VideoReadError, ValueError) as err:
            kept = (f"; the {len(meta['videos'])} videos ingested before it are saved in "
                    f"{str(out)!r}" if meta["videos"] else "")
            raise VideoReadError(f"{err}{kept}") from err
        frames = ep if frames is None else torch.cat([frames, ep])
        meta["videos"].append({"file": name, "episode": next_episode, "frames": ep.shape[0],
                               "stage_steps": steps[name]})
        meta["num_frames"] = frames.shape[0]
        save_frames(out, frames, meta)
        next_episode += 1
    if frames is None:
        raise ValueError("no videos were ingested")
    return frames
