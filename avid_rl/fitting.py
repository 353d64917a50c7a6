"""The one minibatch training loop (Adam, progress bar, scalar logging) that the comparison
methods' networks share: BC's policy, BCO's inverse model, the pixel-space ablation's
classifiers and dynamics, the TCN embedding. Each supplies only its loss of one batch.

The world model and the CycleGAN keep their own loops (ELBO / GAN alternation, periodic
pictures and resumable checkpoints) but log through the same TorchRL ``Logger`` interface
with the same ``<component>/<scalar>`` names (:mod:`avid_rl.loggers`).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn
from tqdm.auto import tqdm

BatchLoss = Callable[[torch.Generator], torch.Tensor]
"""``loss(generator)``: draw one minibatch with ``generator`` and return its scalar loss."""


def fit_minibatches(module: nn.Module, batch_loss: BatchLoss, *, steps: int, lr: float,
                    seed: int, name: str, logger: object | None = None,
                    log_every: int = 50) -> list[float]:
    """Train ``module`` for ``steps`` Adam steps on ``batch_loss``; the per-step losses.

    Batches are drawn from a generator seeded with ``seed`` (same seed, same run). With a
    TorchRL ``logger``, ``<name>/loss`` is logged every ``log_every`` steps and at the end.
    The module is left in eval mode.
    """
    if steps < 0:
        raise ValueError(f"{name}: steps must be >= 0, got {steps}")
    gen = torch.Generator().manual_seed(int(seed))
    opt = torch.optim.Adam(module.parameters(), lr=lr)
    losses: list[float] = []
    module.train()
    for step in tqdm(range(1, int(steps) + 1), desc=name, unit="step", leave=False):
        loss = batch_loss(gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
        if logger is not None and (step % log_every == 0 or step == steps):
            logger.log_scalar(f"{name}/loss", losses[-1], step=step)
    module.eval()
    return losses


__all__ = ["BatchLoss", "fit_minibatches"]
