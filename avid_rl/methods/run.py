"""Running a comparison method: build its runner, load its data, give it its translator.

``run_method(cfg, out_dir)`` is what the main job (:func:`avid_rl.jobs.run_main`) calls for
any non-avid method: it builds the runner from ``cfg.method`` (its ``_target_``), loads the
datasets the runner class names in ``needs`` through the cached collect phase
(:mod:`avid_rl.runs.phases`), resolves the run's translator for a runner with
``translated = True``, and writes ``results.json`` + ``trials.csv`` into ``out_dir``.
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from avid_rl.methods.common import MethodRunner, Translator
from avid_rl.runs.results import RESULTS_FILE, DataBudget, build_results, write_results

log = logging.getLogger("avid_rl.methods")


def build_runner(method_cfg: Any) -> MethodRunner:
    """Instantiate ``cfg.method`` (``_target_`` + hyperparameters) into a runner."""
    from hydra.utils import instantiate

    if isinstance(method_cfg, DictConfig):
        method_cfg = OmegaConf.to_container(method_cfg, resolve=True)
    method_cfg = {k: v for k, v in dict(method_cfg).items() if k != "raise_errors"}
    name = method_cfg.get("name")
    if "_target_" not in method_cfg:
        raise ValueError(f"method {name!r} has no _target_: its conf/method/<name>.yaml names "
                         "the runner class (a MethodRunner)")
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
    Otherwise, in order: the cached translator phase (given the collect phase's
    ``data_summary``: ``avid_rl.runs.phases.translator_phase(cfg, data)`` and
    ``build_translator_from``, the very CycleGAN AVID's run uses); a configured
    ``translator.checkpoint`` or a translator that needs no training (``oracle``), via
    ``avid_rl.translation.build_translator``; else a CycleGAN trained here on the run's
    random human + human demo frames vs random robot frames (``translator.train``), under
    ``out_dir/cyclegan``.
    """
    from avid_rl.loggers import make_logger
    from avid_rl.runs import phases
    from avid_rl.translation import build_translator, train_cyclegan

    node = OmegaConf.select(cfg, "translator", default=None)
    name = OmegaConf.select(cfg, "translator.name", default=None)
    if node is None or name in (None, "identity"):
        return None, "identity"
    if data_summary is not None:
        summary = phases.translator_phase(cfg, data_summary)
        return phases.build_translator_from(cfg, summary).eval(), f"{name} (pipeline cache)"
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
                           OmegaConf.to_container(node, resolve=True), out,
                           device=str(OmegaConf.select(cfg, "device", default="cpu")),
                           logger=make_logger(OmegaConf.select(cfg, "logger", default=None),
                                              "cyclegan", out))
    return model.eval(), f"{name} (trained in {out})"


def load_datasets(cfg: DictConfig, names: tuple[str, ...] | None = None
                  ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The collected datasets ``names`` (``None``: all) through the cached collect phase,
    and the phase's summary."""
    from avid_rl.data.storage import FrameDataset
    from avid_rl.runs import phases

    _, summary = phases.collect_phase(cfg)
    names = names or tuple(k for k in summary if isinstance(summary[k], dict)
                           and "path" in summary[k])
    missing = [n for n in names if n not in summary]
    if missing:
        raise KeyError(f"collect phase produced {sorted(summary)}, not {missing}")
    datasets = {n: FrameDataset.load(summary[n]["path"]) for n in names}
    demos = datasets.get("human_demos")
    if demos is not None:  # the same instruction frames as AVID's
        marked = phases.with_instruction_marks(cfg, demos.frames)
        if marked is not demos.frames:
            datasets["human_demos"] = FrameDataset(marked.to_tensordict(), demos.meta)
    return datasets, summary


def attach_shared_rl(runner: MethodRunner, cfg: DictConfig, data_summary: dict[str, Any]
                     ) -> None:
    """Give a runner with ``world_model_provider``/``planner_factory`` (TCN) AVID's own RL
    subroutine: the cached world model phase and ``cfg.planner`` (latent CEM)."""
    from avid_rl.runs import phases

    if not hasattr(runner, "world_model_provider"):
        return
    if not OmegaConf.select(cfg, "method.shared_rl", default=True):
        return
    phase_fn = phases.world_model_phase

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
        datasets, data_summary = load_datasets(cfg, runner.needs)
        attach_shared_rl(runner, cfg, data_summary)
        if translator is None and runner.translated:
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
