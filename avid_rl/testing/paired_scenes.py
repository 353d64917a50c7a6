"""Synthetic paired human/robot images for tests, docs and benchmarks (no simulator).

Each scene is a table-coloured background with a "cup" (a white block) and an arm reaching
down from the top edge to an effector, at random positions. In the human domain the arm is
a blue sleeve ending in a skin-toned hand (disc); in the robot domain a thin grey link
ending in a grey gripper (square) with a red stripe, at the same place, so the pair
``(human[i], robot[i])`` is the exact translation target of ``human[i]``.
"""

from __future__ import annotations

import torch


def paired_scenes(n: int, image_size: int = 64, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """``(human, robot)`` uint8 ``[n, S, S, 3]`` showing the same scenes in the two domains."""
    if n < 1 or image_size < 8:
        raise ValueError(f"need n >= 1 and image_size >= 8, got {n}, {image_size}")
    g = torch.Generator().manual_seed(seed)
    s = image_size
    yy, xx = torch.meshgrid(torch.arange(s), torch.arange(s), indexing="ij")
    base = torch.tensor([150, 120, 90], dtype=torch.uint8)
    human = base.expand(n, s, s, 3).clone()
    robot = human.clone()
    r = max(2, s // 8)
    cup = torch.randint(0, s - 2 * r, (n, 2), generator=g)
    eff = torch.randint(r, s - r, (n, 2), generator=g)
    colour = {name: torch.tensor(c, dtype=torch.uint8) for name, c in {
        "cup": (240, 240, 245), "sleeve": (40, 60, 150), "skin": (225, 170, 140),
        "metal": (60, 60, 70), "accent": (200, 30, 30)}.items()}
    for i in range(n):
        cy, cx = cup[i].tolist()
        for img in (human, robot):
            img[i, cy:cy + 2 * r, cx:cx + r + r // 2] = colour["cup"]
        ey, ex = eff[i].tolist()
        # the arm comes down from the top edge to the effector
        human[i][(yy < ey) & ((xx - ex).abs() <= r // 2 + 1)] = colour["sleeve"]
        robot[i][(yy < ey) & ((xx - ex).abs() <= max(1, r // 3))] = colour["metal"]
        human[i][(yy - ey) ** 2 + (xx - ex) ** 2 <= r * r] = colour["skin"]
        box = ((yy - ey).abs() <= r) & ((xx - ex).abs() <= r)
        robot[i][box] = colour["metal"]
        robot[i][box & ((yy - ey).abs() <= max(1, r // 3))] = colour["accent"]
    return human, robot


def two_colour(n: int, image_size: int = 32, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Tiny paired domain: the same random discs, yellow on blue (human) vs red on green."""
    g = torch.Generator().manual_seed(seed)
    s = image_size
    yy, xx = torch.meshgrid(torch.arange(s), torch.arange(s), indexing="ij")
    human = torch.tensor([30, 40, 160], dtype=torch.uint8).expand(n, s, s, 3).clone()
    robot = torch.tensor([40, 150, 60], dtype=torch.uint8).expand(n, s, s, 3).clone()
    centres = torch.randint(s // 4, 3 * s // 4, (n, 2), generator=g)
    radii = torch.randint(s // 8, s // 4, (n,), generator=g)
    for i in range(n):
        cy, cx = centres[i].tolist()
        mask = (yy - cy) ** 2 + (xx - cx) ** 2 <= int(radii[i]) ** 2
        human[i][mask] = torch.tensor([230, 220, 40], dtype=torch.uint8)
        robot[i][mask] = torch.tensor([210, 40, 40], dtype=torch.uint8)
    return human, robot
