"""Held-out evaluation of a world model: reconstruction and k-step open-loop prediction.

``evaluate_world_model(model, held_out, k)`` cuts every held-out episode into windows of
``k + 1`` frames and reports

- ``recon_mse`` / ``recon_psnr``: decode(encode mean) against the frame (pixels in [0, 1]);
- ``pred_latent_mse_j``: squared error (mean over latent dims) between the latent after j
  predicted transitions from the first frame's encoding and the encoder mean of frame j;
- ``pred_pixel_mse_j``: pixel MSE of the decoded prediction against frame j;
- ``pred_latent_rel_j``: ``pred_latent_mse_j`` divided by ``latent_variance`` (the variance
  of the encoder means over the windows' frames, averaged over latent dims), so 1.0 means no
  better than guessing the mean latent and the figure does not depend on the latent's scale
  (the issue's target for planning is <= 0.3 at the planning horizon);

for j = 1..k, plus the ``_k`` values under ``pred_latent_mse`` / ``pred_pixel_mse`` /
``pred_latent_rel``.
``main`` is the command (``python -m avid_rl.world_model.evaluate --checkpoint ...
--data ... --k 8 --out eval/``) that writes it as JSON and CSV.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
from pathlib import Path
from typing import Any

import torch

from avid_rl import keys
from avid_rl.data.storage import FrameDataset, check_writable, episode_bounds
from avid_rl.world_model.model import WorldModel, pixels_to_float
from avid_rl.world_model.train import load_world_model


def _windows(dataset: FrameDataset, length: int, stride: int, max_windows: int | None
             ) -> list[int]:
    starts: list[int] = []
    for lo, hi in episode_bounds(dataset.frames.get(keys.EPISODE)):
        starts += list(range(lo, hi - length + 1, stride))
    if max_windows is not None:
        starts = starts[:max_windows]
    return starts


@torch.no_grad()
def evaluate_world_model(model: WorldModel, held_out: FrameDataset, k: int,
                         max_windows: int | None = 256, stride: int | None = None,
                         batch_size: int = 64) -> dict[str, Any]:
    """Reconstruction and k-step prediction errors on held-out episodes (see module doc)."""
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    stride = stride or k
    starts = _windows(held_out, k + 1, stride, max_windows)
    if not starts:
        raise ValueError(f"no held-out episode has the {k + 1} frames a {k}-step prediction needs")
    model.eval()
    pixels_all = held_out.frames.get(keys.PIXELS)
    actions_all = held_out.frames.get(keys.ACTION)
    idx = torch.tensor(starts)[:, None] + torch.arange(k + 1)[None]  # [W, k+1]
    sums = {"recon": 0.0, "lat": torch.zeros(k), "pix": torch.zeros(k)}
    means: list[torch.Tensor] = []
    n = 0
    for b in range(0, len(starts), batch_size):
        ib = idx[b:b + batch_size]
        pixels = pixels_all[ib.flatten()].reshape(*ib.shape, *pixels_all.shape[1:])
        actions = actions_all[ib.flatten()].reshape(*ib.shape, -1).float()
        target = pixels_to_float(pixels)  # [w, k+1, 3, H, W]
        enc = model.encode(pixels)[0]  # [w, k+1, D]
        means.append(enc.flatten(0, 1))
        sums["recon"] += float((model.decode(enc).clamp(0, 1) - target).pow(2).mean(
            dim=(1, 2, 3, 4)).sum())
        pred = model.open_loop(pixels[:, 0], actions[:, :-1])  # [w, k+1, D]
        sums["lat"] += (pred[:, 1:] - enc[:, 1:]).pow(2).mean(-1).sum(0)
        img = model.decode(pred[:, 1:]).clamp(0, 1)
        sums["pix"] += (img - target[:, 1:]).pow(2).mean(dim=(2, 3, 4)).sum(0)
        n += ib.shape[0]
    recon = sums["recon"] / n
    variance = max(float(torch.cat(means).var(0).mean()), 1e-12)
    out: dict[str, Any] = {
        "k": k, "windows": n, "recon_mse": recon,
        "recon_psnr": 10 * math.log10(1.0 / max(recon, 1e-12)),
        "latent_variance": variance,
        "pred_latent_mse": float(sums["lat"][-1] / n), "pred_pixel_mse": float(sums["pix"][-1] / n),
        "pred_latent_rel": float(sums["lat"][-1] / n) / variance,
    }
    for j in range(k):
        out[f"pred_latent_mse_{j + 1}"] = float(sums["lat"][j] / n)
        out[f"pred_latent_rel_{j + 1}"] = float(sums["lat"][j] / n) / variance
        out[f"pred_pixel_mse_{j + 1}"] = float(sums["pix"][j] / n)
    return out


def write_evaluation(result: dict[str, Any], out_dir: str | os.PathLike) -> tuple[Path, Path]:
    """``world_model_eval.json`` (all numbers) and ``world_model_eval.csv`` (per step j)."""
    out = check_writable(out_dir)
    js = out / "world_model_eval.json"
    js.write_text(json.dumps(result, indent=2))
    cs = out / "world_model_eval.csv"
    with cs.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "pred_latent_mse", "pred_latent_rel", "pred_pixel_mse", "recon_mse"])
        for j in range(1, result["k"] + 1):
            w.writerow([j, result[f"pred_latent_mse_{j}"], result[f"pred_latent_rel_{j}"],
                        result[f"pred_pixel_mse_{j}"], result["recon_mse"]])
    return js, cs


def evaluate_command(checkpoint: str, data: str, k: int = 8, out: str = "world_model_eval",
                     max_windows: int = 256) -> dict[str, Any]:
    """Load a checkpoint and a held-out dataset folder, evaluate, write JSON + CSV."""
    model = load_world_model(checkpoint)
    result = evaluate_world_model(model, FrameDataset.load(data), k, max_windows=max_windows)
    result.update(checkpoint=str(checkpoint), data=str(data))
    write_evaluation(result, out)
    return result


def main(argv: list[str] | None = None) -> None:
    """CLI: ``python -m avid_rl.world_model.evaluate --checkpoint C --data D [--k K --out O]``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="world_model.pt or checkpoint.pt")
    p.add_argument("--data", required=True, help="held-out frame dataset folder")
    p.add_argument("--k", type=int, default=8, help="open-loop prediction steps")
    p.add_argument("--out", default="world_model_eval", help="output folder")
    p.add_argument("--max-windows", type=int, default=256)
    a = p.parse_args(argv)
    result = evaluate_command(a.checkpoint, a.data, a.k, a.out, a.max_windows)
    print(json.dumps({k: v for k, v in result.items() if not k[-1].isdigit()}, indent=2))


if __name__ == "__main__":
    main()
