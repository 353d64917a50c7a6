"""Shared test set-up: headless rendering and small, deterministic torch."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

import avid_rl  # noqa: E402,F401  (sets import order: torch before dm_control)

torch.set_num_threads(min(2, torch.get_num_threads()))
