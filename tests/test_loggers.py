"""The ``logger=`` group: every training loop logs ``<component>/<scalar>`` through the
configured TorchRL logger (csv and tensorboard tested here)."""

from __future__ import annotations

import json

import pytest
import torch
from hydra import compose, initialize_config_dir

from avid_rl import config_dir
from avid_rl.fitting import fit_minibatches
from avid_rl.learning.oracles import SimOracle
from avid_rl.learning.stagewise import AlgorithmConfig, StageWiseTrainer
from avid_rl.loggers import make_logger
from avid_rl.testing.toy import make_toy


def logger_cfg(name: str):
    with initialize_config_dir(config_dir(), version_base="1.3"):
        return compose("config", overrides=["preset=smoke", f"logger={name}"]).logger


def tensorboard_scalars(folder) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = sorted(folder.rglob("events.out.tfevents.*"))
    assert events, f"no tensorboard event file under {folder}"
    acc = EventAccumulator(str(events[0].parent))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def _fit_tiny(logger) -> list[float]:
    net = torch.nn.Linear(3, 1)
    x, y = torch.randn(32, 3), torch.randn(32, 1)

    def batch_loss(gen: torch.Generator) -> torch.Tensor:
        idx = torch.randint(0, 32, (8,), generator=gen)
        return torch.nn.functional.mse_loss(net(x[idx]), y[idx])

    return fit_minibatches(net, batch_loss, steps=5, lr=1e-2, seed=0, name="bc",
                           logger=logger, log_every=2)


def test_csv_logger_writes_component_scalars(tmp_path) -> None:
    losses = _fit_tiny(make_logger(logger_cfg("csv"), "bc", tmp_path))
    rows = (tmp_path / "bc" / "scalars" / "bc" / "loss.csv").read_text().splitlines()
    steps = [int(r.split(",")[0]) for r in rows]
    assert steps == [2, 4, 5]
    assert float(rows[-1].split(",")[1]) == pytest.approx(losses[-1], rel=1e-5)


def test_tensorboard_logger_writes_the_same_names(tmp_path) -> None:
    losses = _fit_tiny(make_logger(logger_cfg("tensorboard"), "bc", tmp_path))
    scalars = tensorboard_scalars(tmp_path / "bc")
    assert [s for s, _ in scalars["bc/loss"]] == [2, 4, 5]
    assert scalars["bc/loss"][-1][1] == pytest.approx(losses[-1], rel=1e-5)


def test_algorithm_1_logs_every_attempt(tmp_path) -> None:
    world, model, clf, planner = make_toy(bias=(0.0, 0.06, 0.0))
    cfg = AlgorithmConfig(attempt_steps=15, explore_steps=6, explore_queries=3, progress=False,
                          budget={"passes": 2, "images": 400})
    logger = make_logger(logger_cfg("tensorboard"), "algorithm", tmp_path / "logs")
    with StageWiseTrainer(world, model, clf, planner, SimOracle(), cfg, tmp_path / "run",
                          logger=logger) as trainer:
        summary = trainer.run()
    attempts = [json.loads(line) for line in
                (tmp_path / "run" / "attempts.jsonl").read_text().splitlines()]
    scalars = tensorboard_scalars(tmp_path / "logs" / "algorithm")
    assert [s for s, _ in scalars["algorithm/images"]] == [a["attempt"] for a in attempts]
    assert scalars["algorithm/queries"][-1][1] == attempts[-1]["queries"]
    assert summary["retrains"] > 0  # (the toy's kernel classifiers have no loss to log)


def test_missing_logger_package_is_named_before_any_work(tmp_path) -> None:
    try:
        import mlflow  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match=r"logger=mlflow needs the 'mlflow' package"):
            make_logger(logger_cfg("mlflow"), "world_model", tmp_path)
        from avid_rl.validate import ConfigError, validate_config

        with initialize_config_dir(config_dir(), version_base="1.3"):
            cfg = compose("config", overrides=["preset=smoke", "logger=mlflow"])
        with pytest.raises(ConfigError, match=r"bad logger config: .*mlflow"):
            validate_config(cfg)
        assert not any(tmp_path.iterdir())  # nothing written
    else:  # with mlflow installed it must work instead, in a local file store
        logger = make_logger(logger_cfg("mlflow"), "world_model", tmp_path)
        logger.log_scalar("world_model/elbo", 1.0, step=1)
        assert (tmp_path / "world_model" / "mlruns").is_dir()
