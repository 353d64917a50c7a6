"""The paper's comparison methods (§V-A, Tables I and II), one ``method=`` each.

``bc`` (behavioural cloning from robot demos), ``bco`` (BCO from robot demo
observations), ``full_video`` (BCO on translated human demos), ``pixel_space``
(visual-foresight planning with pixel classifiers, stage-wise), ``tcn`` (single-view TCN
reward with AVID's world model and latent CEM). ``avid`` itself is run by the pipeline.

``run_method(cfg, out_dir)`` is what the pipeline calls for any non-avid method: it
loads the collected datasets (the pipeline's cached collect phase), builds the runner
from ``cfg.method`` and writes ``results.json`` + ``trials.csv`` into ``out_dir``.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from avid_rl.learning.evaluate import wilson_interval
from avid_rl.methods.common import MethodRunner, Translator, evaluate, identity_translator
from avid_rl.runs.results import (
    RESULTS_FILE,
    TRIALS_FILE,
    DataBudget,
    build_results,
    write_results,
)

log = logging.getLogger("avid_rl.methods")

# method name -> runner class path (the yaml's _target_ is authoritative; this is for code)
RUNNERS: dict[str, str] = {
    "bc": "avid_rl.methods.bc.BCRunner",
    "bco": "avid_rl.methods.bco.BCORunner",
    "full_video": "avid_rl.methods.full_video.FullVideoRunner",
    "pixel_space": "avid_rl.methods.pixel_space.PixelSpaceRunner",
    "tcn": "avid_rl.methods.tcn.TCNRunner",
}
# datasets each method reads (the Table I rows' sources)
NEEDS: dict[str, tuple[str, ...]] = {
    "bc": ("robot_demos",),
    "bco": ("robot_demos", "robot_random"),
    "full_video": ("human_demos", "human_random", "robot_random"),
    "pixel_space": ("human_demos", "human_random", "robot_random"),
    "tcn": ("human_demos", "robot_random"),
}
TRANSLATED = ("full_video", "pixel_space")  # methods that translate human demos


def build_runner(method_cfg: Any) -> MethodRunner:
    """Instantiate ``cfg.method`` (``_target_`` + hyperparameters) into a runner."""
    from hydra.utils import instantiate

    if isinstance(method_cfg, DictConfig):
        method_cfg = OmegaConf.to_container(method_cfg, resolve=True)
    method_cfg = {k: v for k, v in dict(method_cfg).items() if k != "raise_errors"}
    name = method_cfg.get("name")
    if "_target_" not in method_cfg:
        if name not in RUNNERS:
            raise ValueError(f"unknown method {name!r}; choose one of {sorted(RUNNERS)}")
        method_cfg["_target_"] = RUNNERS[name]
    from hydra.errors import InstantiationException

    try:
        runner = instantiate(method_cfg, _convert_="all")
    except InstantiationException as err:  # surface the runner's own message (bad value)
        cause = err.__cause__
        if isinstance(cause, ValueError | TypeError):
            raise type(cause)(f"method {name!r}: {cause}") from err
        raise
    if not isinstance(runner, MethodRunner):
        raise TypeError(f"method {name!r}: {method_cfg['_target_']} is not a MethodRunner")
    return runner


def resolve_translator(cfg: DictConfig, datasets: dict[str, Any] | None = None,
                       out_dir: str | os.PathLike | None = None,
                       data_summary: dict[str, Any] | None = None
                       ) -> tuple[Translator | None, str]:
    """The run's human->robot translator, and a label saying where it came from.

    ``translator=identity`` (or none) gives ``None``: human frames are used as they are.
    Otherwise, in order: the pipeline's cached translator phase (given the collect phase's
    ``data_summary``: ``avid_rl.pipeline.translator_phase(cfg, data)`` and
    ``build_translator_from``, the very CycleGAN AVID's run uses); a configured
    ``translator.checkpoint`` or a translator that needs no training (``oracle``), via
    ``avid_rl.translation.build_translator``; else a CycleGAN trained here on the run's
    random human + human demo frames vs random robot frames (``translator.train``), under
    ``out_dir/cyclegan``.
    """
    from avid_rl.translation import build_translator, train_cyclegan

    node = OmegaConf.select(cfg, "translator", default=None)
    name = OmegaConf.select(cfg, "translator.name", default=None)
    if node is None or name in (None, "identity"):
        return None, "identity"
    from avid_rl import pipeline

    phase_fn = getattr(pipeline, "translator_phase", None)
    build_from = getattr(pipeline, "build_translator_from", None)
    if phase_fn is not None and build_from is not None and data_summary is not None:
        summary = phase_fn(cfg, data_summary)
        return build_from(cfg, summary).eval(), f"{name} (pipeline cache)"
    if name != "cyclegan" or OmegaConf.select(cfg, "translator.checkpoint", default=None):
        return build_translator(node).eval(), str(name)
    if not datasets or "robot_random" not in datasets:
        raise ValueError("training a CycleGAN needs the robot_random dataset")
    import torch

    human = [datasets[k].frames.get("pixels") for k in ("human_random", "human_demos")
             if k in datasets]
    if not human:
        raise ValueError("training a CycleGAN needs human_random or human_demos frames")
    out = Path(out_dir or ".") / "cyclegan"
    model = train_cyclegan(torch.cat([torch.as_tensor(h) for h in human]),
                           torch.as_tensor(datasets["robot_random"].frames.get("pixels")),
                           OmegaConf.to_container(node, resolve=True), out, device="cpu")
    return model.eval(), f"{name} (trained in {out})"


def load_datasets(cfg: DictConfig, names: tuple[str, ...] | None = None
                  ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The collected datasets (through the pipeline's cached collect phase) and its summary."""
    from avid_rl.data.storage import FrameDataset
    from avid_rl.pipeline import collect_phase

    _, summary = collect_phase(cfg)
    names = names or tuple(k for k in summary if isinstance(summary[k], dict)
                           and "path" in summary[k])
    missing = [n for n in names if n not in summary]
    if missing:
        raise KeyError(f"collect phase produced {sorted(summary)}, not {missing}")
    return {n: FrameDataset.load(summary[n]["path"]) for n in names}, summary


def attach_shared_rl(runner: MethodRunner, cfg: DictConfig, data_summary: dict[str, Any]
                     ) -> None:
    """Give a runner with ``world_model_provider``/``planner_factory`` (TCN) AVID's own RL
    subroutine: the pipeline's cached world model and ``cfg.planner`` (latent CEM)."""
    from avid_rl import pipeline

    phase_fn = getattr(pipeline, "world_model_phase", None)
    if phase_fn is None or not hasattr(runner, "world_model_provider"):
        return
    if not OmegaConf.select(cfg, "method.shared_rl", default=True):
        return

    def provider() -> Any:
        from avid_rl.world_model.train import load_world_model

        return load_world_model(phase_fn(cfg, data_summary)["model"])

    runner.world_model_provider = provider
    if OmegaConf.select(cfg, "planner._target_", default=None):
        from hydra.utils import instantiate

        sizes = dict(getattr(runner, "planner_cfg", {}) or {})

        def factory(model: Any, reward_fn: Any) -> Any:
            # AVID's planner class and settings; the method's own sizes on top (TCN decodes
            # and embeds every predicted frame, so it cannot afford AVID's candidate count)
            made = instantiate(cfg.planner, **sizes)
            return made(model=model, reward_fn=reward_fn) if callable(made) and not hasattr(
                made, "plan") else made

        runner.planner_factory = factory


def run_method(cfg: DictConfig, out_dir: str | os.PathLike | None = None, *,
               translator: Translator | None = None) -> dict[str, Any]:
    """Run the non-avid method ``cfg.method.name`` end to end into ``out_dir``.

    ``out_dir`` defaults to Hydra's run folder (or ``.``). A failure writes a ``failed``
    results.json there (the sweep tables report it) and re-raises, unless
    ``method.raise_errors`` is false: sweeps set that (``++method.raise_errors=false``) so
    one failed job neither aborts a basic-launcher sweep nor gets its siblings cancelled
    by submitit; the failed results.json is then returned.
    """
    if out_dir is None:
        try:
            from hydra.core.hydra_config import HydraConfig

            out_dir = HydraConfig.get().runtime.output_dir
        except ValueError:
            out_dir = "."
    out = Path(out_dir)
    name = OmegaConf.select(cfg, "method.name")
    try:
        runner = build_runner(cfg.method)
        datasets, data_summary = load_datasets(cfg, NEEDS.get(name))
        attach_shared_rl(runner, cfg, data_summary)
        if translator is None and name in TRANSLATED:
            translator, label = resolve_translator(cfg, datasets, out, data_summary)
        else:
            label = "given" if translator is not None else "none"
    except Exception as err:
        _write_failure(cfg, out, err)
        if OmegaConf.select(cfg, "method.raise_errors", default=True):
            raise
        log.exception("method %s failed before training; recorded in %s", name, out)
        return json.loads((out / RESULTS_FILE).read_text())
    log.info("method %s (translator: %s) -> %s", name, label, out)
    runner.translator_label = label
    try:
        return runner.run(cfg, datasets, out, translator=translator)
    except Exception:
        if OmegaConf.select(cfg, "method.raise_errors", default=True):
            raise
        log.exception("method %s failed; recorded in %s", name, out / RESULTS_FILE)
        return json.loads((out / RESULTS_FILE).read_text())


def _write_failure(cfg: DictConfig, out: Path, err: BaseException) -> None:
    """Record a run that failed before its runner started (bad config, no data)."""
    name = str(OmegaConf.select(cfg, "method.name", default="?"))
    assumptions = OmegaConf.select(cfg, "method.assumptions", default=None)
    assumptions = (OmegaConf.to_container(assumptions) if assumptions is not None
                   else dict.fromkeys(("stage_aware", "human_obs", "robot_obs",
                                       "robot_actions"), False))
    results = build_results(
        method=name, task=str(OmegaConf.select(cfg, "task.name", default="?")),
        preset=str(OmegaConf.select(cfg, "preset.name", default="?")),
        seed=int(OmegaConf.select(cfg, "seed", default=0)),
        num_stages=int(OmegaConf.select(cfg, "task.num_stages", default=0)), trials=[],
        budget=DataBudget(), assumptions=assumptions, status="failed",
        error=f"{type(err).__name__}: {err}")
    write_results(out, results, [])


def runner_class(name: str) -> type[MethodRunner]:
    """The runner class of method ``name`` (for docs and tests)."""
    if name not in RUNNERS:
        raise ValueError(f"unknown method {name!r}; choose one of {sorted(RUNNERS)}")
    module, cls = RUNNERS[name].rsplit(".", 1)
    return getattr(importlib.import_module(module), cls)


__all__ = [
    "NEEDS", "RESULTS_FILE", "RUNNERS", "TRIALS_FILE", "DataBudget", "MethodRunner",
    "build_results", "build_runner", "evaluate", "identity_translator",
    "attach_shared_rl", "load_datasets", "resolve_translator", "run_method", "runner_class",
    "wilson_interval", "write_results",
]
