"""EXPLORE (§IV-B, after Algorithm 1): random moves from where a failed attempt ended.

After the oracle says "no", the robot moves randomly from its end state and asks the
oracle several times. That gathers data "within the critical area of what C_s believes is
a success": the frames answered "yes" become positives for C_s, the others (optionally)
negatives. This module holds the two pure pieces the trainer uses: the random actions and
when to ask.
"""

from __future__ import annotations

import numpy as np
import torch


def explore_actions(rng: np.random.Generator, steps: int, action_dim: int,
                    scale: float = 1.0, hold_grip: bool = False) -> torch.Tensor:
    """``steps`` uniform random actions in [-scale, scale]^A (clamped to [-1, 1]), float32.

    ``hold_grip`` draws the last dimension (the gripper: > 0 closes) once and keeps it for
    every step: i.i.d. draws flip the fingers every step or two, so a random move from a
    pose around the handle or cup never keeps them closed long enough to grip it."""
    if steps < 0:
        raise ValueError(f"explore steps must be >= 0, got {steps}")
    actions = rng.uniform(-1.0, 1.0, (steps, action_dim)) * scale
    if hold_grip and steps:
        actions[:, -1] = actions[0, -1]
    return torch.as_tensor(actions, dtype=torch.float32).clamp(-1.0, 1.0)


def query_schedule(steps: int, queries: int) -> list[int]:
    """The 1-based exploration steps after which the oracle is asked: ``queries`` points
    spread evenly, the last one at the end (e.g. 10 steps, 3 queries -> [3, 7, 10])."""
    if queries < 0 or steps < 0:
        raise ValueError("explore steps and queries must be >= 0")
    if queries and not steps:
        raise ValueError("explore queries need explore steps > 0")
    return sorted({max(1, round((j + 1) * steps / queries)) for j in range(queries)})
