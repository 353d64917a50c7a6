"""Shared test set-up: headless rendering and small, deterministic torch."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402

import avid_rl  # noqa: E402,F401  (sets import order: torch before dm_control)

torch.set_num_threads(min(2, torch.get_num_threads()))


@pytest.fixture(scope="module")
def one_thread():
    """One intra-op thread for a module (``pytestmark = pytest.mark.usefixtures(...)``):
    on a shared 2-core machine two threads per tiny matmul thrash (8x slower)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
