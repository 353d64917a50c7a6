"""Every member of every config group instantiates under every preset (not only composes)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from avid_rl import config_dir
from avid_rl.methods import build_runner
from avid_rl.runs.components import (
    algorithm_cfg,
    build_classifiers,
    build_eval_planner,
    build_planner,
    build_world_model,
)
from avid_rl.translation import build_translator

PRESETS = ("smoke", "quick", "long", "paper")
GROUPS = {g: sorted(p.stem for p in (Path(config_dir()) / g).glob("*.yaml"))
          for g in ("planner", "translator", "oracle", "method", "task")}


def _cfg(preset: str, *overrides: str):
    with initialize_config_dir(config_dir(), version_base="1.3"):
        return compose("config", overrides=[f"preset={preset}", *overrides])


@pytest.fixture(scope="module")
def tiny_model():
    return build_world_model(_cfg("smoke"))


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("planner", GROUPS["planner"])
def test_every_planner_builds_and_plans(preset: str, planner: str, tiny_model) -> None:
    cfg = _cfg(preset, f"planner={planner}", "search.num_candidates=16",
               "search.num_elites=2", "search.iterations=1", "search.horizon=2",
               "world_model.build.latent_dim=8")
    built = build_planner(cfg, tiny_model)
    action = built.plan(torch.zeros(1, 8), lambda z: -z.pow(2).sum(-1))
    assert action.shape == (4,) and action.abs().max() <= 1


@pytest.mark.parametrize("preset", PRESETS)
def test_every_sized_component_builds(preset: str) -> None:
    cfg = _cfg(preset)
    algo = algorithm_cfg(cfg)
    assert algo.eval.trials >= 1
    model = build_world_model(cfg)
    classifiers = build_classifiers(cfg)
    assert classifiers.latent_dim == model.latent_dim
    assert build_planner(cfg, model).planner.horizon == cfg.search.horizon


def test_evaluation_planner_takes_its_own_settings_and_leaves_trainings_alone(
        tiny_model: torch.nn.Module) -> None:
    sizes = ("search.num_candidates=16", "search.num_elites=2")
    cfg = _cfg("smoke", *sizes, "algorithm.eval.planner.action_repeat=2",
               "algorithm.eval.planner.horizon=3")
    trained, evaluated = build_planner(cfg, tiny_model), build_eval_planner(cfg, tiny_model)
    assert (trained.planner.action_repeat, trained.planner.horizon) == (1, cfg.search.horizon)
    assert (evaluated.planner.action_repeat, evaluated.planner.horizon) == (2, 3)
    assert evaluated.planner.num_candidates == trained.planner.num_candidates == 16
    plain = build_eval_planner(_cfg("smoke", *sizes), tiny_model)  # nulls: as in training
    assert (plain.planner.action_repeat, plain.planner.horizon) == (1, cfg.search.horizon)


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("method", GROUPS["method"])
def test_every_method_builds(preset: str, method: str) -> None:
    cfg = _cfg(preset, f"method={method}")
    if method == "avid":  # run by the pipeline itself: no runner class
        assert cfg.method.assumptions.stage_aware
        return
    assert build_runner(cfg.method).name == method


@pytest.mark.parametrize("translator", GROUPS["translator"])
def test_every_translator_builds(translator: str) -> None:
    cfg = _cfg("smoke", f"translator={translator}")
    assert callable(build_translator(cfg.translator))


@pytest.mark.parametrize("oracle", [o for o in GROUPS["oracle"] if o not in ("keyboard",
                                                                              "scripted")])
def test_every_self_contained_oracle_builds(oracle: str) -> None:
    cfg = _cfg("smoke", f"oracle={oracle}")
    assert instantiate(cfg.oracle).num_queries == 0


@pytest.mark.parametrize("task", ["coffee", "cup_retrieval"])
def test_long_preset_keeps_the_papers_budgets(task: str) -> None:
    """``preset=long`` differs from ``paper`` in model sizes only: the paper's demos, random
    data and online images per task, and at least the 20 evaluation trials the issue's
    targets are stated for."""
    long, paper = _cfg("long", f"task={task}"), _cfg("paper", f"task={task}")
    budget = long.task.budget
    assert long.data.human_demos.episodes == budget.human_demos == paper.data.human_demos.episodes
    assert long.data.robot_random.episodes == budget.robot_random_episodes
    assert long.data.human_random.episodes == budget.human_random_episodes
    assert algorithm_cfg(long).budget.images == budget.online_images
    assert algorithm_cfg(long).eval.trials >= 20
    assert long.world_model.train.steps < paper.world_model.train.steps
