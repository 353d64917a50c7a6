"""Fail fast: the whole config is checked before any job does any work.

:func:`validate_config` dry-builds every component the main job can use — the world model,
the stage classifiers, the planner (with that model), Algorithm 1's settings, the feedback
oracle, the translator's network, the comparison method's runner, the lab's task — and
checks the data budgets, so a bad value anywhere (``world_model.build.latent_dim=-3``,
``planner.horizon=0``, ``oracle.p=1.5``) is refused in a second or two, naming the key, the
value and what is allowed, whatever job was asked for. Building costs nothing that matters
(small networks, no training, no rendering); the lab's task is composed without physics.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf


class ConfigError(ValueError):
    """A user error in the config or the inputs it names: one clear message, no traceback."""

    def __init__(self, message: str, hint: str | None = None) -> None:
        super().__init__(message)
        self.hint = hint


def _check(section: str, build: Callable[[], Any]) -> Any:
    from hydra.errors import InstantiationException

    try:
        return build()
    except ConfigError:
        raise
    except (ValueError, TypeError, KeyError, InstantiationException) as err:
        cause = err.__cause__ if isinstance(err, InstantiationException) and err.__cause__ \
            else err
        raise ConfigError(f"bad {section} config: {cause}",
                          hint=f"fix {section}.<key>=<value> on the command line; "
                          f"`avid-rl --cfg job` prints the composed config") from err


def _positive_budgets(cfg: DictConfig) -> None:
    for name in ("human_demos", "human_random", "robot_random", "robot_demos"):
        node = OmegaConf.select(cfg, f"data.{name}")
        if node is None:
            continue
        for key in ("episodes", "steps"):
            value = node.get(key)
            if value is not None and int(value) < 1:
                raise ConfigError(f"data.{name}.{key}={value}: must be >= 1")
    from avid_rl.data.collect import check_grip_switch

    try:
        check_grip_switch(OmegaConf.select(cfg, "data.robot_random.grip_switch"))
    except ValueError as err:
        raise ConfigError(str(err)) from err
    size = OmegaConf.select(cfg, "env.image_size")
    if size is not None and (int(size) < 16 or int(size) & (int(size) - 1)):
        raise ConfigError(f"env.image_size={size}: must be a power of two >= 16 (the "
                          f"world model's conv stack halves it down to 4)")


def validate_config(cfg: DictConfig) -> None:
    """Dry-build everything ``cfg`` configures; :class:`ConfigError` on the first bad value."""
    from hydra.utils import instantiate

    from avid_rl.runs.components import (
        algorithm_cfg,
        build_classifiers,
        build_eval_planner,
        build_planner,
        build_world_model,
    )
    from avid_rl.world_model.train import check_train_config

    _positive_budgets(cfg)
    from avid_rl.threads import thread_share

    _check("threads", lambda: thread_share(OmegaConf.select(cfg, "threads", default=None),
                                           busy=0.0))
    model = _check("world_model.build", lambda: build_world_model(cfg))
    _check("world_model.train", lambda: check_train_config(
        OmegaConf.to_container(cfg.world_model.train, resolve=True)))
    _check("world_model.build.ensemble", lambda: _ensemble(cfg))
    _check("classifier.build", lambda: build_classifiers(cfg))
    _check("classifier.train", lambda: _classifier_train(cfg))
    _check("instructions", lambda: _instructions(cfg))
    _check("planner", lambda: build_planner(cfg, model))
    _check("algorithm", lambda: algorithm_cfg(cfg))
    _check("algorithm.stop_at", lambda: _one_per_stage(cfg, "algorithm.stop_at", "rule"))
    _check("algorithm.eval.planner", lambda: build_eval_planner(cfg, model))
    if OmegaConf.select(cfg, "oracle._target_", default="").endswith("KeyboardOracle"):
        check_terminal()
    elif not OmegaConf.select(cfg, "oracle._target_", default="").endswith(
            "ScriptedOracle"):
        _check("oracle", lambda: instantiate(cfg.oracle))
    _check("translator", lambda: _translator(cfg))
    if OmegaConf.select(cfg, "method.name", default="avid") != "avid":
        from avid_rl.methods import build_runner

        _check("method", lambda: build_runner(cfg.method))
    _check("task", lambda: _task(cfg))
    if OmegaConf.select(cfg, "logger", default=None) is not None:
        from avid_rl.loggers import check_logger

        _check("logger", lambda: check_logger(cfg.logger))


def _classifier_train(cfg: DictConfig) -> None:
    window = int(OmegaConf.select(cfg, "classifier.train.approach_positives", default=0))
    decay = float(OmegaConf.select(cfg, "classifier.train.approach_decay", default=1.0))
    if window < 0:
        raise ValueError(f"approach_positives={window}: must be >= 0 (0 = off)")
    hold = int(OmegaConf.select(cfg, "classifier.train.hold_positives", default=0))
    if hold < 0:
        raise ValueError(f"hold_positives={hold}: must be >= 0 (0 = off)")
    if not 0.0 < decay <= 1.0:
        raise ValueError(f"approach_decay={decay}: must be in (0, 1] (1 = hard positives)")
    scale = float(OmegaConf.select(cfg, "classifier.train.approach_scale", default=1.0))
    if not 0.0 < scale <= 1.0:
        raise ValueError(f"approach_scale={scale}: must be in (0, 1] (1 = labels decay**k)")


def _ensemble(cfg: DictConfig) -> None:
    members = OmegaConf.select(cfg, "world_model.build.ensemble", default=0)
    refit = int(OmegaConf.select(cfg, "world_model.train.refit_steps", default=0))
    if members and not refit:
        raise ValueError(f"world_model.build.ensemble={members}: the members are fitted by the "
                         "dynamics refit, so it needs world_model.train.refit_steps > 0")


def _instructions(cfg: DictConfig) -> None:
    delay = OmegaConf.select(cfg, "instructions.delay", default=0)
    values = list(delay) if isinstance(delay, ListConfig) else [delay]
    if any(not isinstance(v, int) or isinstance(v, bool) or v < 0 for v in values):
        raise ValueError(f"instructions.delay={delay!r}: must be a whole number of steps >= 0 "
                         "(0 = the first frame each stage is done), or a list of them, one "
                         "per stage")
    _one_per_stage(cfg, "instructions.delay", "value")


def _one_per_stage(cfg: DictConfig, key: str, what: str) -> None:
    """A list at ``key`` must hold one ``what`` per stage of the task."""
    values = OmegaConf.select(cfg, key, default=None)
    stages = OmegaConf.select(cfg, "task.num_stages", default=None)
    if isinstance(values, ListConfig) and stages is not None and len(values) != int(stages):
        raise ValueError(f"{key}={list(values)}: a list needs one {what} per stage of task "
                         f"{OmegaConf.select(cfg, 'task.name')!r} ({stages}), got "
                         f"{len(values)}")


def _translator(cfg: DictConfig) -> Any:
    from avid_rl.translation import build_translator

    tcfg = OmegaConf.to_container(cfg.translator, resolve=True)
    tcfg.pop("checkpoint", None)  # the trained weights come later; the network must build
    return build_translator(tcfg)


def _task(cfg: DictConfig) -> Any:
    from avid_rl.data.collect import random_data_settings
    from avid_rl.sim.tasks import make_task

    random_data_settings(cfg)
    env = cfg.env
    return make_task(cfg.task.name, embodiment="robot", image_size=int(env.image_size),
                     control_timestep=float(env.control_timestep), shadows=bool(env.shadows),
                     workspace_low=list(env.workspace.low),
                     workspace_high=list(env.workspace.high), max_speed=float(env.max_speed),
                     **dict(cfg.task.get("sim") or {}))


def check_terminal() -> None:
    """The keyboard oracle needs a person at a terminal: refuse at start-up without one."""
    if not (sys.stdin.isatty() and os.isatty(sys.stdin.fileno())):
        raise ConfigError("oracle=keyboard needs a terminal on stdin (a person answers the "
                          "success queries) and stdin is not one",
                          hint="run avid-rl from a terminal, or use oracle=sim / oracle=noisy")


def check_writable_folder(path: str | os.PathLike, what: str) -> Path:
    """``path`` exists (or can be made) and can be written, or a ConfigError naming it."""
    from avid_rl.data.storage import check_writable

    try:
        return check_writable(path)
    except PermissionError as err:
        raise ConfigError(f"{what}: {err}", hint=f"point {what} at a folder you can write") \
            from err
