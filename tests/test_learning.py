"""AVID's whole loop learns where perception is easy (the point lab, avid_rl.testing.point_lab).

The real world model, stage classifiers, latent CEM, Algorithm 1 with the sim oracle and
AVID's evaluator; the same run with the random planner is the floor. On the simulated lab
the loop does not beat random yet (docs/diagnose.md); this is the contract that the loop
itself works when the latent holds what the stages need.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from avid_rl.testing.point_lab import run_point_lab


def test_avid_gets_the_stages_done_more_often_than_the_random_planner(tmp_path: Path) -> None:
    avid = run_point_lab(tmp_path / "avid", planner="cem", seed=0)
    floor = run_point_lab(tmp_path / "random", planner="random", seed=0)
    for stage in (1, 2):  # the 95 % intervals do not overlap
        assert avid.interval(stage)[0] > floor.interval(stage)[1], (stage, avid, floor)
    assert avid.key_presses[0] >= 1  # it learned with feedback: a confirmed goal at least
    with pytest.raises(ValueError, match="planner"):
        run_point_lab(tmp_path / "x", planner="tcn")
