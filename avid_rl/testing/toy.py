"""A tiny, fast, deterministic stand-in world for the stage machine (tests, docs, smoke runs).

:class:`PointWorld` is a point on the segment [0, 1] moved by ``action[0]``; its "pixels"
encode the position (every pixel's red channel is ``round(255 x)``), stage ``i``'s predicate
is "x within ``radius`` of ``centers[i-1]``" and an optional ``trap`` interval is
unrecoverable (the cup fell over). :class:`PointModel` is a trivially correct encoder
(latent = position) whose dynamics gain is fitted from data by least squares.
:class:`KernelClassifiers` are kernel-density success classifiers on the latent that learn
from positives/negatives the way AVID's classifiers are meant to (a false positive labelled
negative stops firing; confirmed goal images pull the peak to the true region).
:class:`LineSearchPlanner` is a small MPC: constant-action rollouts through the model, best
summed reward wins. All four satisfy the protocols in :mod:`avid_rl.learning.stagewise`.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from torch import nn

from avid_rl import keys


class PointWorld:
    """The 1-D point world; see the module docstring. Deterministic unless ``noise`` > 0."""

    def __init__(self, centers: tuple[float, ...] = (0.3, 0.55, 0.8), radius: float = 0.05,
                 start: float = 0.05, gain: float = 0.05, image_size: int = 8, noise: float = 0.0,
                 trap: tuple[float, float] | None = None, action_dim: int = 4,
                 render: str = "colour", dot: int = 4) -> None:
        if not centers:
            raise ValueError("PointWorld needs at least one stage centre")
        if render not in ("colour", "dot"):
            raise ValueError(f"render must be 'colour' or 'dot', got {render!r}")
        # "colour": every pixel encodes x; "dot": a dot x of the way across a dark frame,
        # which is how a robot's gripper shows its position
        self.render, self.dot = render, int(dot)
        self.centers = tuple(float(c) for c in centers)
        self.num_stages = len(self.centers)
        self.action_dim = action_dim
        self.radius, self.start, self.gain = radius, start, gain
        self.image_size, self.noise, self.trap = image_size, noise, trap
        self.x = start
        self.rng = np.random.default_rng(0)

    def _obs(self) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        value = int(round(self.x * 255))
        pixels = torch.zeros(self.image_size, self.image_size, 3, dtype=torch.uint8)
        if self.render == "dot":
            left = int(round(self.x * (self.image_size - self.dot)))
            top = (self.image_size - self.dot) // 2
            pixels[top:top + self.dot, left:left + self.dot] = 255
        else:
            pixels[..., 0] = value
            pixels[..., 1] = 255 - value
        preds = torch.tensor([abs(self.x - c) < self.radius for c in self.centers])
        bad = self.trap is not None and self.trap[0] <= self.x <= self.trap[1]
        position = torch.tensor([self.x], dtype=torch.float32)
        return pixels, {"predicates": preds, "position": position,
                        "unrecoverable": torch.tensor(bad)}

    def reset(self, seed: int | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Back to ``start`` (the noise RNG reseeded from ``seed``)."""
        self.rng = np.random.default_rng(seed)
        self.x = self.start
        return self._obs()

    def step(self, action: torch.Tensor, goal: int | None = None
             ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        a = float(torch.as_tensor(action).reshape(-1)[0].clamp(-1, 1))
        dx = self.gain * a + (self.noise * self.rng.standard_normal() if self.noise else 0.0)
        self.x = float(np.clip(self.x + dx, 0.0, 1.0))
        return self._obs()

    def snapshot(self) -> dict[str, Any]:
        return {"x": self.x, "rng": json.dumps(self.rng.bit_generator.state)}

    def restore(self, snapshot: dict[str, Any]) -> None:
        self.x = float(snapshot["x"])
        self.rng.bit_generator.state = json.loads(snapshot["rng"])

    def set_position(self, x: float) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Teleport (tests and docs use it to stage a situation)."""
        self.x = float(x)
        return self._obs()


class PointModel(nn.Module):
    """Encoder latent = position (exact); dynamics z' = clip(z + gain * a0), gain fitted."""

    def __init__(self, gain: float = 0.03) -> None:
        super().__init__()
        self.register_buffer("gain", torch.tensor(float(gain)))
        self.register_buffer("fits", torch.tensor(0))

    def encode(self, pixels: torch.Tensor) -> torch.Tensor:
        return point_latent(pixels)

    def transition(self, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return (latent + self.gain * action[..., :1]).clamp(0.0, 1.0)

    def fit(self, frames: TensorDict, steps: int) -> None:
        """Least-squares gain from consecutive frames of the same episode (clipped moves out)."""
        z = self.encode(frames.get(keys.PIXELS)).squeeze(-1)
        a = frames.get(keys.ACTION)[:, 0].float()
        ep = frames.get(keys.EPISODE)
        same = ep[1:] == ep[:-1]
        dz, a0 = (z[1:] - z[:-1])[same], a[:-1][same]
        inside = (z[:-1][same] > 0.01) & (z[:-1][same] < 0.99) & (a0.abs() > 1e-3)
        if int(inside.sum()) >= 2:
            dz, a0 = dz[inside], a0[inside]
            self.gain.fill_(float((dz * a0).sum() / (a0 * a0).sum()))
        self.fits += 1


def point_latent(pixels: torch.Tensor) -> torch.Tensor:
    """The toy's exact encoder: a PointWorld image -> its position ``[..., 1]``."""
    pixels = torch.as_tensor(pixels)
    return pixels[..., 0].float().mean(dim=(-1, -2)).unsqueeze(-1) / 255.0


class KernelClassifiers(nn.Module):
    """C_i(z) = P_i / (P_i + N_i + λ·pool + b): kernel sums over labelled latents.

    ``P_i`` sums over stage ``i``'s positives (instruction latents + confirmed goal images),
    ``N_i`` over its labelled negatives, ``pool`` is the mean kernel over the retraining
    pool (all robot frames as weak negatives, as in the paper's initial training) and ``b``
    a constant prior for "anything else is not this stage". Labels arrive as images and are
    kept as images: ``fit(encode, ...)`` re-encodes them with the encoder it is given, as
    AVID's classifiers do; between fits a new label is encoded with the last encoder seen
    (the nonparametric classifier uses it at once). The classifier has no weights, so
    ``steps`` has nothing to iterate.
    """

    def __init__(self, positives: dict[int, list[float]], bandwidth: float = 0.02,
                 pool_weight: float = 0.2, max_labels: int = 256, tail: float = 0.01,
                 max_pool: int = 128, background: float = 0.3) -> None:
        super().__init__()
        self.background = background
        self.max_pool = max_pool
        self.tail = tail
        self.num_stages = max(positives)
        self.bandwidth, self.pool_weight, self.max_labels = bandwidth, pool_weight, max_labels
        self.encode = point_latent
        for s in range(self.num_stages + 1):
            pos = torch.tensor(positives.get(s, []), dtype=torch.float32).reshape(-1, 1)
            self.register_buffer(f"instr_{s}", pos)  # the stage's instruction latents
            self.register_buffer(f"pos_{s}", pos.clone())
            self.register_buffer(f"neg_{s}", torch.zeros(0, 1))
            self.register_buffer(f"pos_images_{s}", torch.zeros(0, dtype=torch.uint8))
            self.register_buffer(f"neg_images_{s}", torch.zeros(0, dtype=torch.uint8))
        self.register_buffer("pool", torch.zeros(0, 1))

    def _kernel(self, z: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
        if ref.shape[0] == 0:
            return torch.zeros(z.shape[0])
        d2 = ((z[:, None, 0] - ref[None, :, 0]) / self.bandwidth) ** 2
        # Gaussian core (sharp decisions) + a faint Cauchy tail (a reward slope far away).
        return (torch.exp(-0.5 * d2) + self.tail / (1.0 + d2)).sum(-1)

    def prob(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        if not 0 <= stage <= self.num_stages:
            raise ValueError(f"stage {stage} outside 0..{self.num_stages}")
        z = latent.reshape(-1, latent.shape[-1])[:, :1].float()
        p = self._kernel(z, getattr(self, f"pos_{stage}"))
        n = self._kernel(z, getattr(self, f"neg_{stage}"))
        pool = self._kernel(z, self.pool) / max(1, self.pool.shape[0])
        return p / (p + n + self.pool_weight * pool + self.background)

    def log_prob(self, latent: torch.Tensor, stage: int) -> torch.Tensor:
        return torch.log(self.prob(latent, stage).clamp_min(1e-12))

    def _latents(self, images: torch.Tensor) -> torch.Tensor:
        if images.numel() == 0:
            return torch.zeros(0, 1)
        with torch.no_grad():
            return self.encode(images).reshape(images.shape[0], -1)[:, :1].float()

    def _refresh(self, stage: int) -> None:
        instr = getattr(self, f"instr_{stage}")
        setattr(self, f"pos_{stage}",
                torch.cat([instr, self._latents(getattr(self, f"pos_images_{stage}"))]))
        setattr(self, f"neg_{stage}", self._latents(getattr(self, f"neg_images_{stage}")))

    def _add(self, name: str, stage: int, images: torch.Tensor) -> None:
        images = torch.as_tensor(images).to(torch.uint8)
        cur = getattr(self, f"{name}_images_{stage}")
        if cur.numel() == 0:
            cur = images[:0]
        setattr(self, f"{name}_images_{stage}", torch.cat([cur, images])[-self.max_labels:])
        self._refresh(stage)

    def add_positives(self, stage: int, images: torch.Tensor) -> None:
        self._add("pos", stage, images)

    def add_negatives(self, stage: int, images: torch.Tensor) -> None:
        self._add("neg", stage, images)

    def fit(self, encode, negatives_pool: torch.Tensor, steps: int) -> None:
        self.encode = encode
        pool = self._latents(torch.as_tensor(negatives_pool))
        if pool.shape[0] > self.max_pool:  # evenly thinned: keeps planning cheap
            pool = pool[torch.linspace(0, pool.shape[0] - 1, self.max_pool).long()]
        self.pool = pool.clone()
        for s in range(self.num_stages + 1):
            self._refresh(s)

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> Any:
        for name, value in state.items():  # label buffers change length as labels arrive
            setattr(self, name, value.clone())
        return super().load_state_dict(state, strict=strict)


class LineSearchPlanner:
    """MPC by exhaustive search over "move with action a for k steps, then hold" plans.

    ``candidates`` action values × durations 1..``horizon``, rolled out through the model;
    the plan with the highest summed reward over the horizon wins and its first action is
    returned (a tiny, deterministic stand-in for latent CEM).
    """

    def __init__(self, model: PointModel, candidates: int = 11, horizon: int = 5,
                 action_dim: int = 4) -> None:
        self.model, self.horizon, self.action_dim = model, horizon, action_dim
        values = torch.linspace(-1.0, 1.0, candidates)
        self.values = values.repeat_interleave(horizon)
        self.durations = torch.arange(1, horizon + 1).repeat(candidates)
        self.calls = 0

    def reset(self) -> None:
        self.calls = 0

    def plan(self, latent: torch.Tensor, reward_fn: Any) -> torch.Tensor:
        n = self.values.shape[0]
        z = latent.reshape(1, -1).expand(n, -1)
        total = torch.zeros(n)
        acts = torch.zeros(n, self.action_dim)
        for t in range(self.horizon):
            acts[:, 0] = torch.where(self.durations > t, self.values, torch.zeros(()))
            z = self.model.transition(z, acts)
            total = total + reward_fn(z)
        total = total - 1e-3 * self.values.abs()  # ties: prefer the smaller move
        self.calls += 1
        best = torch.zeros(self.action_dim)
        best[0] = self.values[int(torch.argmax(total))]
        return best


ToyParts = tuple[PointWorld, PointModel, "KernelClassifiers", "LineSearchPlanner"]


def make_toy(centers: tuple[float, ...] = (0.3, 0.55, 0.8), bias: tuple[float, ...] | None = None,
             spread: tuple[float, ...] = (-0.02, 0.0, 0.02), **world_kwargs: Any) -> ToyParts:
    """World, model, classifiers and planner wired together.

    ``bias`` shifts each stage's instruction positive, the toy's version of translation
    artifacts: a shifted classifier fires outside the true region (a false positive the
    oracle must correct). ``spread`` places several instruction positives per stage, as a
    few translated demos would.
    """
    world = PointWorld(centers=centers, **world_kwargs)
    bias = bias or tuple(0.0 for _ in centers)
    positives = {0: [world.start + d for d in spread]}
    for i, (c, b) in enumerate(zip(centers, bias, strict=True), start=1):
        positives[i] = [c + b + d for d in spread]
    model = PointModel()
    classifiers = KernelClassifiers(positives)
    planner = LineSearchPlanner(model, action_dim=world.action_dim)
    return world, model, classifiers, planner
