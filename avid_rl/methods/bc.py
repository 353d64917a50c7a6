"""Behavioural cloning from scripted robot demonstrations (the paper's "oracle" row).

Supervised regression of the demonstrated action from the current image, on the
``robot_demos`` dataset (pixels *and* actions: Table I's robot observations + actions).
No pretraining, no online data; not stage-aware.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from avid_rl import keys
from avid_rl.data.storage import FrameDataset
from avid_rl.files import save_checkpoint
from avid_rl.methods.common import (
    ConvPolicyNet,
    DataBudget,
    MethodRunner,
    NetPolicy,
    Trained,
    Translator,
    cfg_select,
    fit_policy,
    require_dataset,
    transition_index,
)


def demo_pairs(dataset: FrameDataset) -> tuple[torch.Tensor, torch.Tensor]:
    """(pixels, action) of every demo frame that has an action (not an episode's last)."""
    idx = transition_index(dataset)
    if idx.numel() == 0:
        raise ValueError("demo dataset has no (frame, action) pairs: episodes of one frame?")
    pixels = torch.as_tensor(dataset.frames.get(keys.PIXELS))[idx].clone()
    actions = torch.as_tensor(dataset.frames.get(keys.ACTION))[idx].float().clone()
    return pixels, actions


class BCRunner(MethodRunner):
    """BC: ``ConvPolicyNet`` (uint8 64×64 -> action in [-1, 1]) by MSE or Gaussian NLL."""

    name = "bc"
    needs = ("robot_demos",)

    def __init__(self, train_steps: int = 2000, batch_size: int = 64, lr: float = 1e-3,
                 loss: str = "mse", channels: int = 16, hidden: int = 64,
                 augment_pad: int = 2, **common: Any) -> None:
        super().__init__(**common)
        if loss not in ("mse", "nll"):
            raise ValueError(f"bc loss must be 'mse' or 'nll', got {loss!r}")
        self.train_steps, self.batch_size, self.lr, self.loss = (
            int(train_steps), int(batch_size), float(lr), loss)
        self.channels, self.hidden, self.augment_pad = int(channels), int(hidden), int(augment_pad)

    def train(self, cfg: Any, datasets: Mapping[str, FrameDataset], out_dir: Path, *,
              translator: Translator | None, env: Any) -> Trained:
        demos = require_dataset(datasets, "robot_demos", self.name)
        pixels, actions = demo_pairs(demos)
        net = ConvPolicyNet(4, self.channels, self.hidden, image_size=pixels.shape[-2])
        losses = fit_policy(net, pixels, actions, steps=self.train_steps,
                            batch_size=self.batch_size, lr=self.lr, loss=self.loss,
                            seed=int(cfg_select(cfg, "seed", 0)), augment_pad=self.augment_pad,
                            desc="bc", logger=self.logger)
        save_checkpoint(net.state_dict(), out_dir / "policy.pt")
        return Trained(NetPolicy(net), DataBudget(demo=len(demos)),
                       extra={"final_loss": losses[-1] if losses else None,
                              "train_pairs": int(pixels.shape[0])})
