"""Translation fidelity against paired renders (only a simulator can give these).

For held-out human frames and the robot rendered in the same states, each translator's
output is compared per pixel with the paired render: mean absolute error on [0, 1] pixel
values (L1) and PSNR (dB, peak 1.0, averaged over images). An optional classifier (any
callable from uint8 images to stage ids) adds *stage agreement*: the fraction of frames
whose translated image is classified as the same stage as the paired render (or as the
given true stages).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch

from avid_rl.files import atomic_write

FIELDS = ["translator", "n", "l1", "psnr_db", "stage_agreement"]


def _check(name: str, x: torch.Tensor) -> None:
    if not isinstance(x, torch.Tensor) or x.dtype != torch.uint8 or x.ndim != 4 \
            or x.shape[-1] != 3:
        got = f"{x.dtype} {tuple(x.shape)}" if isinstance(x, torch.Tensor) else type(x).__name__
        raise ValueError(f"{name} must be uint8 [N, H, W, 3], got {got}")


def l1_error(a: torch.Tensor, b: torch.Tensor) -> float:
    """Mean absolute pixel difference of two uint8 image stacks, on a [0, 1] scale."""
    return float((a.float() - b.float()).abs().mean() / 255.0)


def psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    """Mean per-image PSNR in dB (peak 1.0); identical images count as 100 dB."""
    mse = ((a.float() - b.float()) / 255.0).pow(2).flatten(1).mean(1)
    vals = torch.where(mse > 0, -10 * torch.log10(mse.clamp_min(1e-10)), torch.full_like(mse, 100))
    return float(vals.mean())


def fidelity_report(human: torch.Tensor, paired: torch.Tensor,
                    translators: Mapping[str, Callable[[torch.Tensor], torch.Tensor]],
                    path: str | os.PathLike, classifier: Callable | None = None,
                    stages: torch.Tensor | None = None, batch_size: int = 256
                    ) -> list[dict[str, Any]]:
    """Score each translator on ``human`` against ``paired``; write one CSV row per translator.

    ``translators`` maps a name to a callable on uint8 ``[B, H, W, 3]`` (``CycleGAN``,
    ``IdentityTranslator``, ...). Returns the rows written (``translator, n, l1, psnr_db,
    stage_agreement``; the last is empty without a classifier).
    """
    _check("human", human)
    _check("paired", paired)
    if human.shape != paired.shape:
        raise ValueError(f"human {tuple(human.shape)} and paired {tuple(paired.shape)} differ")
    if not translators:
        raise ValueError("no translators to score")
    if stages is not None and stages.shape[0] != human.shape[0]:
        raise ValueError(f"{stages.shape[0]} stages for {human.shape[0]} frames")
    reference = None
    if classifier is not None:
        reference = stages if stages is not None else torch.as_tensor(classifier(paired))
    rows = []
    for name, translate in translators.items():
        with torch.no_grad():
            out = torch.cat([translate(c) for c in human.split(batch_size)], 0)
        _check(f"output of translator {name!r}", out)
        if out.shape != paired.shape:
            raise ValueError(f"translator {name!r} returned {tuple(out.shape)}, expected "
                             f"{tuple(paired.shape)}")
        row: dict[str, Any] = {"translator": name, "n": int(human.shape[0]),
                               "l1": l1_error(out, paired), "psnr_db": psnr(out, paired),
                               "stage_agreement": ""}
        if classifier is not None:
            pred = torch.as_tensor(classifier(out)).reshape(-1)
            row["stage_agreement"] = float((pred == reference.reshape(-1).to(pred)).float().mean())
        for k in ("l1", "psnr_db"):
            if not math.isfinite(row[k]):
                raise ValueError(f"translator {name!r} gave a non-finite {k}")
        rows.append(row)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def write(tmp: Path) -> None:
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=FIELDS)
            writer.writeheader()
            for row in rows:
                writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v)
                                 for k, v in row.items()})

    atomic_write(path, write)
    return rows
