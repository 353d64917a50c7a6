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


@pytest.mark.parametrize("render,world_model_steps", [
    ("colour", 400),  # the frame's colour is the position
    ("dot", 1500),    # a 4-px dot: the position is *where* something is, as for a gripper
])
def test_avid_gets_the_stages_done_more_often_than_the_random_planner(
        tmp_path: Path, render: str, world_model_steps: int) -> None:
    kw = {"seed": 0, "render": render, "world_model_steps": world_model_steps}
    avid = run_point_lab(tmp_path / "avid", planner="cem", **kw)
    # the floor resumes AVID's finished world model: the runs differ only in the planner
    floor = run_point_lab(tmp_path / "random", planner="random",
                          world_model_from=tmp_path / "avid", **kw)
    for stage in (1, 2):  # the 95 % intervals do not overlap
        assert avid.interval(stage)[0] > floor.interval(stage)[1], (stage, avid, floor)
    assert avid.key_presses[0] >= 1  # it learned with feedback: a confirmed goal at least
    with pytest.raises(ValueError, match="planner"):
        run_point_lab(tmp_path / "x", planner="tcn")
    with pytest.raises(ValueError, match="no world-model checkpoint"):
        run_point_lab(tmp_path / "x", world_model_from=tmp_path / "nowhere")
    with pytest.raises(ValueError, match=f"trained {world_model_steps} steps, not"):
        run_point_lab(tmp_path / "x", render=render, world_model_steps=world_model_steps + 1,
                      world_model_from=tmp_path / "avid")


def test_point_world_dot_render_shows_where_the_point_is() -> None:
    from avid_rl.testing.toy import PointWorld

    world = PointWorld(image_size=32, render="dot", dot=4)
    for x in (0.0, 0.5, 1.0):
        px = world.set_position(x)[0]
        cols = px[..., 0].amax(0).nonzero().flatten()
        assert px.dtype.is_floating_point is False and len(cols) == 4
        assert int(cols[0]) == round(x * 28)
    with pytest.raises(ValueError, match="render"):
        PointWorld(render="sketch")
