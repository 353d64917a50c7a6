"""Atomic file writes: every file the toolkit writes is whole or absent, never half-written.

Each helper writes to a temporary sibling and ``os.replace``-s it over the target, so a
crash or a ``kill -9`` in the middle leaves the previous version (or nothing) in place.
One place for it: checkpoints, results, logs and pictures all go through here.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

CHECKPOINT = "checkpoint.pt"
"""The file name of a training's resumable state, in every training's output folder."""


def _tmp_of(path: Path) -> Path:
    # keep the suffix last (``x.tmp.png``): writers such as matplotlib pick the format from it
    return path.with_name(f"{path.stem}.tmp{path.suffix}" if path.suffix else f"{path.name}.tmp")


def atomic_write(path: str | os.PathLike, write: Callable[[Path], Any]) -> Path:
    """Call ``write(tmp)`` to fill a temporary sibling of ``path``, then rename it over ``path``."""
    path = Path(path)
    tmp = _tmp_of(path)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():  # the writer failed: drop its partial output, keep the old file
            tmp.unlink()
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def save_checkpoint(state: Any, path: str | os.PathLike) -> Path:
    """``torch.save(state)`` to ``path`` atomically (plain tensors and containers, so that
    :func:`load_checkpoint` can read it with ``weights_only=True``)."""
    return atomic_write(path, lambda tmp: torch.save(state, tmp))


def load_checkpoint(path: str | os.PathLike, what: str = "checkpoint") -> Any:
    """``torch.load(path, weights_only=True)`` on CPU, with an error that names the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no {what} at {str(path)!r}")
    return torch.load(path, map_location="cpu", weights_only=True)


def save_figure(fig: Any, path: str | os.PathLike, **savefig_kwargs: Any) -> Path:
    """``fig.savefig`` to ``path`` atomically (the format comes from the suffix)."""
    return atomic_write(path, lambda tmp: fig.savefig(tmp, **savefig_kwargs))


__all__ = ["CHECKPOINT", "atomic_write", "atomic_write_text", "load_checkpoint", "save_checkpoint",
           "save_figure"]
