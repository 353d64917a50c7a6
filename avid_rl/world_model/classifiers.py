"""Per-stage success classifiers C_0..C_S on world-model latents (AVID §III-C).

C_i's positives are the encoded instruction images of stage i (plus goal images the
robot reached and a person confirmed); its negatives are "all other robot images": the
background pool (``set_background``), the other stages' positives, and explicit negatives
added online (the robot's false successes and EXPLORE frames). Stage 0 is the initial
state, whose "instruction images" are the demos' first frames. The loss is class-balanced
(every minibatch draws half positives, half negatives), so 10 positives against thousands
of negatives still train. ``log_prob`` is the planner's reward.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn


class StageClassifiers(nn.Module):
    """S+1 binary classifiers (small MLPs; ``hidden=()`` gives logistic heads) on latents."""

    def __init__(self, num_stages: int, latent_dim: int, hidden: Sequence[int] = (64,),
                 lr: float = 1e-3, weight_decay: float = 1e-4, batch_size: int = 256,
                 steps: int = 500, noise_std: float = 0.0,
                 other_positives_as_negatives: bool = True, seed: int = 0) -> None:
        super().__init__()
        if num_stages < 1 or latent_dim < 1:
            raise ValueError("need num_stages >= 1 and latent_dim >= 1, "
                             f"got {num_stages}, {latent_dim}")
        self.num_stages, self.latent_dim = int(num_stages), int(latent_dim)
        self.lr, self.weight_decay, self.batch_size = lr, weight_decay, int(batch_size)
        self.default_steps, self.noise_std = int(steps), float(noise_std)
        self.other_positives_as_negatives = other_positives_as_negatives
        self.generator = torch.Generator().manual_seed(seed)
        self.heads = nn.ModuleList(self._head(list(hidden)) for _ in range(num_stages + 1))
        # per-head input standardisation, set by fit() from that head's training set: the
        # latent scale is arbitrary (early in training the KL keeps it tiny)
        self.register_buffer("input_loc", torch.zeros(num_stages + 1, latent_dim))
        self.register_buffer("input_scale", torch.ones(num_stages + 1, latent_dim))
        empty = torch.zeros(0, latent_dim)
        self.positives: list[torch.Tensor] = [empty.clone() for _ in range(num_stages + 1)]
        self.negatives: list[torch.Tensor] = [empty.clone() for _ in range(num_stages + 1)]
        self.background = empty.clone()

    def _head(self, hidden: list[int]) -> nn.Sequential:
        layers: list[nn.Module] = []
        d = self.latent_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        layers.append(nn.Linear(d, 1))
        return nn.Sequential(*layers)

    # -------------------------------------------------------------------------- data
    def _check(self, stage: int, latents: torch.Tensor | None = None) -> None:
        if not 0 <= int(stage) <= self.num_stages:
            raise ValueError(f"stage must be in 0..{self.num_stages}, got {stage}")
        if latents is not None and (latents.ndim != 2 or latents.shape[1] != self.latent_dim):
            raise ValueError(f"latents must be [N, {self.latent_dim}], got {tuple(latents.shape)}")

    def add_positives(self, stage: int, latents: torch.Tensor) -> None:
        """Append positive examples (encoded instruction / confirmed goal images) for C_stage."""
        self._check(stage, latents)
        self.positives[stage] = torch.cat([self.positives[stage], latents.detach().cpu().float()])

    def add_negatives(self, stage: int, latents: torch.Tensor) -> None:
        """Append explicit negatives for C_stage (false successes, EXPLORE frames)."""
        self._check(stage, latents)
        self.negatives[stage] = torch.cat([self.negatives[stage], latents.detach().cpu().float()])

    def set_background(self, latents: torch.Tensor) -> None:
        """Replace the pool of "all other robot images" (negatives for every stage)."""
        if latents.ndim != 2 or latents.shape[1] != self.latent_dim:
            raise ValueError(f"latents must be [N, {self.latent_dim}], got {tuple(latents.shape)}")
        self.background = latents.detach().cpu().float().clone()

    def training_set(self, stage: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(positives, negatives) C_stage trains on."""
        self._check(stage)
        negs = [self.background, self.negatives[stage]]
        if self.other_positives_as_negatives:
            negs += [p for j, p in enumerate(self.positives) if j != stage]
        return self.positives[stage], torch.cat(negs)

    # ------------------------------------------------------------------------- model
    def logits(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        """Logit of C_stage for latents ``[..., D]`` -> ``[...]``."""
        self._check(stage)
        x = (latent - self.input_loc[stage]) / self.input_scale[stage]
        return self.heads[stage](x).squeeze(-1)

    def prob(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        """C_stage(latent) in (0, 1), shape ``[...]``."""
        return torch.sigmoid(self.logits(latent, stage))

    def log_prob(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        """log C_stage(latent) (numerically stable), shape ``[...]``: the planner's reward."""
        return F.logsigmoid(self.logits(latent, stage))

    def fit(self, steps: int | None = None, negatives_pool: torch.Tensor | None = None,
            stages: Sequence[int] | None = None) -> dict[int, float]:
        """Retrain C_0..C_S (or ``stages``) with the class-balanced loss; returns final losses.

        A classifier with no positives or no negatives is left untouched (and reported as
        ``nan``). ``negatives_pool`` is a shortcut for ``set_background`` first.
        """
        if negatives_pool is not None:
            self.set_background(negatives_pool)
        steps = self.default_steps if steps is None else int(steps)
        losses: dict[int, float] = {}
        device = next(self.parameters()).device
        for stage in (range(self.num_stages + 1) if stages is None else stages):
            pos, neg = self.training_set(stage)
            if len(pos) == 0 or len(neg) == 0:
                losses[int(stage)] = float("nan")
                continue
            pos, neg = pos.to(device), neg.to(device)
            both = torch.cat([pos, neg])
            self.input_loc[stage] = both.mean(0)
            self.input_scale[stage] = both.std(0).clamp(min=1e-6) if len(both) > 1 else 1.0
            head = self.heads[stage]
            opt = torch.optim.Adam(head.parameters(), lr=self.lr, weight_decay=self.weight_decay)
            half = max(1, self.batch_size // 2)
            loss = torch.zeros(())
            for _ in range(steps):
                ip = torch.randint(len(pos), (half,), generator=self.generator)
                ineg = torch.randint(len(neg), (half,), generator=self.generator)
                x = torch.cat([pos[ip.to(device)], neg[ineg.to(device)]])
                if self.noise_std > 0:
                    x = x + self.noise_std * torch.randn(x.shape, generator=self.generator).to(x)
                y = torch.cat([torch.ones(half), torch.zeros(half)]).to(x)
                loss = F.binary_cross_entropy_with_logits(self.logits(x, stage), y)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            losses[int(stage)] = float(loss.detach())
        return losses

    # ------------------------------------------------------------------- checkpoint
    def get_extra_state(self) -> dict[str, Any]:
        # the sampler's RNG too, so a resumed run refits exactly as an uninterrupted one
        state: dict[str, Any] = {"background": self.background,
                                 "generator": self.generator.get_state()}
        for i in range(self.num_stages + 1):
            state[f"positives_{i}"] = self.positives[i]
            state[f"negatives_{i}"] = self.negatives[i]
        return state

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self.background = state["background"]
        if "generator" in state:
            self.generator.set_state(state["generator"])
        self.positives = [state[f"positives_{i}"] for i in range(self.num_stages + 1)]
        self.negatives = [state[f"negatives_{i}"] for i in range(self.num_stages + 1)]


@torch.no_grad()
def accuracy(classifiers: StageClassifiers, stage: int, positives: torch.Tensor,
             negatives: torch.Tensor, threshold: float = 0.5) -> dict[str, float]:
    """Held-out accuracy of C_stage on given positive / negative latents.

    ``balanced_accuracy`` (mean of the true-positive and true-negative rates) is the one to
    read when positives are rare.
    """
    tpr = float((classifiers.prob(positives, stage) > threshold).float().mean()) if len(
        positives) else float("nan")
    tnr = float((classifiers.prob(negatives, stage) <= threshold).float().mean()) if len(
        negatives) else float("nan")
    n_p, n_n = len(positives), len(negatives)
    acc = (tpr * n_p + tnr * n_n) / max(1, n_p + n_n) if n_p and n_n else (tpr if n_p else tnr)
    return {"accuracy": acc, "balanced_accuracy": 0.5 * (tpr + tnr), "tpr": tpr, "tnr": tnr,
            "n_pos": n_p, "n_neg": n_n}


@torch.no_grad()
def precision_recall(classifiers: StageClassifiers, latents: torch.Tensor, labels: torch.Tensor,
                     stage: int, threshold: float = 0.5) -> dict[str, float]:
    """Precision / recall / F1 of C_stage against ground truth.

    ``labels`` is bool ``[N]`` (frame is a stage-``stage`` success) or int ``[N]`` stage
    labels (compared ``== stage``), e.g. the simulator's predicates on the frames.
    """
    if labels.shape[0] != latents.shape[0]:
        raise ValueError(f"labels has {labels.shape[0]} rows but latents has {latents.shape[0]}")
    truth = labels.bool() if labels.dtype == torch.bool else labels == stage
    pred = classifiers.prob(latents, stage) > threshold
    tp = int((pred & truth).sum())
    fp = int((pred & ~truth).sum())
    fn = int((~pred & truth).sum())
    tn = int((~pred & ~truth).sum())
    precision = tp / (tp + fp) if tp + fp else float("nan")
    recall = tp / (tp + fn) if tp + fn else float("nan")
    f1 = (2 * precision * recall / (precision + recall)
          if tp and precision + recall > 0 else 0.0 if tp + fp + fn else float("nan"))
    return {"precision": precision, "recall": recall, "f1": f1, "tp": tp, "fp": fp, "fn": fn,
            "tn": tn}
