"""The phase cache and AVID's cached phases: collect, translator, instructions, world model,
classifiers.

Each phase's output is cached under ``cfg.cache_dir/<phase>/<key>``, where the key hashes
exactly the config sections the phase depends on (its own and its inputs'). A rerun, or a
run that shares a phase with an earlier one (a different planner, say), reuses the
output instead of recomputing it. A phase is written into ``<key>.partial`` and renamed to
``<key>`` only once it has succeeded (with its ``done.json``), so a folder under the real
name is always complete and an interrupted phase is redone (resuming from a training
checkpoint left in its partial folder), never half-reused. The jobs that run them are in
:mod:`avid_rl.jobs`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from avid_rl import keys
from avid_rl.data.storage import FrameDataset
from avid_rl.files import atomic_write_text, save_checkpoint
from avid_rl.loggers import make_logger
from avid_rl.runs.components import build_classifiers, build_world_model, to_plain

log = logging.getLogger("avid_rl")

DONE_FILE = "done.json"
PARTIAL_SUFFIX = ".partial"  # a phase folder being written (see Phase.ensure)
# classifiers.pt holds its training images (v2), not latents of the encoder of the day (v1)
CLASSIFIERS_FORMAT = 2


def _resolved(cfg: DictConfig, sections: Sequence[str]) -> dict[str, Any]:
    out = {}
    for name in sections:
        node = OmegaConf.select(cfg, name)
        out[name] = (
            OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node
        )
    return out


# Options added after caches and run folders existed, with the value at which they change
# nothing: at that value they are left out of the phase keys, and a run folder saved before
# they existed still resumes. The tuple names the option whose value decides and that value
# (proprio_keys matter only when proprio is on).
OPTIONS_OFF: dict[str, tuple[str, Any]] = {
    "world_model.build.proprio_dim": ("world_model.build.proprio_dim", 0),
    "world_model.build.proprio_head": ("world_model.build.proprio_head", "mlp"),
    "world_model.train.proprio": ("world_model.train.proprio", 0),
    "world_model.train.proprio_keys": ("world_model.train.proprio", 0),
    "algorithm.retrain.classifier_restart": ("algorithm.retrain.classifier_restart", False),
    "algorithm.stop_at": ("algorithm.stop_at", "first"),
    "translator.build.shadows": ("translator.build.shadows", False),
    "classifier.train.hold_positives": ("classifier.train.hold_positives", 0),
    "classifier.build.success_heads": ("classifier.build.success_heads", False),
    "classifier.build.reward": ("classifier.build.reward", "soft"),
    "classifier.build.unlabelled_prior": ("classifier.build.unlabelled_prior", 0.0),
    "classifier.build.image_shift": ("classifier.build.image_shift", 0),
    "classifier.build.positive_copies": ("classifier.build.image_shift", 0),
    "classifier.train.approach_scale": ("classifier.train.approach_scale", 1.0),
    "algorithm.explore_hold_grip": ("algorithm.explore_hold_grip", False),
    "algorithm.advance_on_explore_yes": ("algorithm.advance_on_explore_yes", False),
    "algorithm.ask_above": ("algorithm.ask_above", None),
    "algorithm.advance_on_peak_yes": ("algorithm.advance_on_peak_yes", False),
    "instructions.delay": ("instructions.delay", 0),
    "task.sim.handle_grasp": ("task.sim.handle_grasp", "contact"),
    "world_model.train.refit_steps": ("world_model.train.refit_steps", 0),
    "world_model.train.refit_horizon": ("world_model.train.refit_steps", 0),
    "world_model.train.refit_batch_size": ("world_model.train.refit_steps", 0),
    "world_model.train.refit_lr": ("world_model.train.refit_steps", 0),
    "planner.grip_hold": ("planner.grip_hold", 0.0),
    "planner.uncertainty_cost": ("planner.uncertainty_cost", 0.0),
    "planner.ensemble_pessimism": ("planner.ensemble_pessimism", None),
    "planner.reward_exp": ("planner.reward_exp", False),
    "planner.grip_hold_start": ("planner.grip_hold_start", "plan"),
    "planner.noise_beta": ("planner.noise_beta", 0.0),
    "world_model.build.ensemble": ("world_model.build.ensemble", 0),
    "data.robot_random.grip_switch": ("data.robot_random.grip_switch", None),
}


def option_is_off(option: str, value_of: Callable[[str], Any]) -> bool:
    """Whether ``option`` is one of :data:`OPTIONS_OFF` and, by ``value_of(path)``, off."""
    if option not in OPTIONS_OFF:
        return False
    switch, off = OPTIONS_OFF[option]
    return value_of(switch) == off


def _drop_off_options(resolved: dict[str, Any]) -> dict[str, Any]:
    missing = object()

    def lookup(path: str) -> tuple[dict | None, str]:
        *parents, leaf = path.split(".")
        node: Any = resolved
        for p in parents:
            node = node.get(p) if isinstance(node, dict) else None
        return (node if isinstance(node, dict) else None), leaf

    def value_of(path: str) -> Any:
        node, leaf = lookup(path)
        return missing if node is None else node.get(leaf, missing)

    drop = [lookup(o) for o in OPTIONS_OFF if value_of(o) is not missing
            and option_is_off(o, value_of)]
    for node, leaf in drop:  # decided first: a switch may itself be dropped
        node.pop(leaf)
    for name in [k for k, v in resolved.items() if v in ({}, None) and any(
            o.split(".")[0] == k for o in OPTIONS_OFF)]:  # a section of off options only,
        # or one a config from before it existed lacks
        resolved.pop(name)
    return resolved


def phase_key(cfg: DictConfig, sections: Sequence[str]) -> str:
    """A short stable hash of the config ``sections`` a phase's output depends on, and of
    the lab's version (every phase is downstream of data recorded in the lab). Options of
    ``OPTIONS_OFF`` at their off value do not count."""
    from avid_rl.sim import SIM_VERSION

    resolved = _drop_off_options(_resolved(cfg, sections))
    blob = json.dumps({**resolved, "sim_version": SIM_VERSION},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


# Config sections each phase depends on, including everything upstream of it.
PHASE_INPUTS: dict[str, tuple[str, ...]] = {
    "collect": ("seed", "task", "env", "data"),
}
PHASE_INPUTS["translator"] = (*PHASE_INPUTS["collect"], "translator")
PHASE_INPUTS["instructions"] = (*PHASE_INPUTS["translator"], "instructions")
PHASE_INPUTS["world_model"] = (*PHASE_INPUTS["collect"], "world_model")
PHASE_INPUTS["classifiers"] = (*PHASE_INPUTS["instructions"], "world_model", "classifier")


class Phase:
    """A cached phase: ``run(out_dir)`` is called only when no finished output exists."""

    def __init__(self, cfg: DictConfig, name: str, sections: Sequence[str] | None = None,
                 version: int = 1) -> None:
        self.name = name
        self.key = phase_key(cfg, sections or PHASE_INPUTS[name])
        if version != 1:  # a new on-disk format: never reuse the old one
            self.key = hashlib.sha256(f"{self.key}-v{version}".encode()).hexdigest()[:12]
        self.dir = Path(cfg.cache_dir) / name / f"{cfg.task.name}-{self.key}"

    @property
    def done(self) -> bool:
        """Whether this phase's output is finished (its ``done.json`` is written)."""
        return (self.dir / DONE_FILE).is_file()

    def summary(self) -> dict[str, Any]:
        """The finished phase's ``done.json``."""
        return json.loads((self.dir / DONE_FILE).read_text())

    @property
    def partial(self) -> Path:
        """Where an unfinished phase works: renamed to :attr:`dir` only once it succeeds."""
        return self.dir.with_name(self.dir.name + PARTIAL_SUFFIX)

    def ensure(self, run: Callable[[Path], dict[str, Any]]) -> dict[str, Any]:
        """The cached summary, or ``run(folder)``'s (plus its wall time), then cached.

        ``run`` works in :attr:`partial`; on success its ``done.json`` is written there and
        the folder is renamed to :attr:`dir` in one step, so a phase folder under its real
        name is always complete. A failed run leaves nothing under the real name: an empty
        partial folder is removed; one holding a training checkpoint stays where it is, and
        the next run of the phase resumes from it.
        """
        if self.done:
            log.info("%s: reusing %s", self.name, self.dir)
            return self.summary()
        if self.dir.exists():  # a folder without done.json (an older layout): start over
            shutil.rmtree(self.dir)
        work = self.partial
        work.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        log.info("%s: running -> %s", self.name, self.dir)
        try:
            summary = {**run(work), "wall_time_s": time.perf_counter() - start}
        except BaseException:
            if not any(p.is_file() for p in work.rglob("*")):
                shutil.rmtree(work, ignore_errors=True)
            raise
        # paths the phase reported point into the partial folder: point them at the real one
        text = json.dumps(summary, indent=2, default=str).replace(str(work), str(self.dir))
        atomic_write_text(work / DONE_FILE, text)
        work.rename(self.dir)
        return json.loads(text)


def collect_phase(cfg: DictConfig) -> tuple[Phase, dict[str, Any]]:
    """Record the four datasets of :mod:`avid_rl.data.collect` (cached)."""
    from avid_rl.data.collect import collect_all

    phase = Phase(cfg, "collect")

    def run(out: Path) -> dict[str, Any]:
        results = collect_all(cfg, out)
        return {
            name: {
                "path": str(r.path),
                "frames": r.frames,
                "episodes": r.episodes,
                "images_per_s": round(r.images_per_s, 1),
                "success_rate": r.success_rate,
            }
            for name, r in results.items()
        }

    return phase, phase.ensure(run)


def load_dataset(data: dict[str, Any], name: str) -> FrameDataset:
    """Dataset ``name`` of the collect phase's summary ``data``."""
    return FrameDataset.load(data[name]["path"])


def with_instruction_marks(cfg: DictConfig, demos: Any) -> Any:
    """Human demo frames with their instruction marks where ``cfg.instructions`` puts them
    (``delay`` steps after each stage's first frame, one number or one per stage; 0: on
    it, as recorded). AVID's phases
    and the comparison methods both read the marks through this."""
    from avid_rl.translation import delay_instructions

    delay = OmegaConf.select(cfg, "instructions.delay", default=0)
    if isinstance(delay, ListConfig):
        delay = [int(d) for d in delay]
    return delay_instructions(demos, delay)


def instruction_demos(cfg: DictConfig, data: dict[str, Any]) -> Any:
    """The collect phase's human demos, marked by :func:`with_instruction_marks`."""
    return with_instruction_marks(cfg, load_dataset(data, "human_demos").frames.to_tensordict())


def translator_phase(cfg: DictConfig, data: dict[str, Any]) -> dict[str, Any]:
    """Train the CycleGAN on human (demos + random) vs random robot images (cached)."""
    phase = Phase(cfg, "translator")
    name = cfg.translator.name

    def run(out: Path) -> dict[str, Any]:
        if name != "cyclegan" or cfg.translator.get("checkpoint"):
            return {"name": name, "checkpoint": cfg.translator.get("checkpoint")}
        from avid_rl.translation import train_cyclegan

        human = torch.cat([load_dataset(data, "human_demos").frames.get(keys.PIXELS),
                           load_dataset(data, "human_random").frames.get(keys.PIXELS)])
        robot = load_dataset(data, "robot_random").frames.get(keys.PIXELS)
        train_cyclegan(human, robot, to_plain(cfg.translator), out, device=cfg.device,
                       logger=make_logger(cfg.get("logger"), "cyclegan", out))
        return {"name": name, "checkpoint": str(out), "human_images": human.shape[0],
                "robot_images": robot.shape[0]}

    return phase.ensure(run)


def build_translator_from(cfg: DictConfig, summary: dict[str, Any]) -> Any:
    """The translator of ``cfg.translator`` with the translator phase's checkpoint."""
    from avid_rl.translation import build_translator

    tcfg = to_plain(cfg.translator)
    if summary.get("checkpoint"):
        tcfg["checkpoint"] = summary["checkpoint"]
    return build_translator(tcfg)


def instructions_phase(cfg: DictConfig, data: dict[str, Any], translator: Any) -> dict[str, Any]:
    """Translate the human demos and keep their stage frames (the instruction images)."""
    from avid_rl.translation import instruction_images, save_instruction_figure

    phase = Phase(cfg, "instructions")

    def run(out: Path) -> dict[str, Any]:
        demos = instruction_demos(cfg, data)
        images = instruction_images(demos, translator)
        torch.save({str(k): v for k, v in images.items()}, out / "instructions.pt")
        episodes = sorted(set(demos.get(keys.EPISODE).tolist()))[:3]
        fig = save_instruction_figure(demos, translator, out / "instructions.png",
                                      episodes=episodes)
        return {"path": str(out / "instructions.pt"), "figure": str(fig),
                "per_stage": {str(k): int(v.shape[0]) for k, v in images.items()}}

    return phase.ensure(run)


def load_instructions(summary: dict[str, Any]) -> dict[int, torch.Tensor]:
    """The instructions phase's images per stage."""
    images = torch.load(summary["path"], weights_only=True)
    return {int(k): v for k, v in images.items()}


WORLD_MODEL_HELD_OUT_EVERY = 10  # the world model never trains on episodes 9, 19, 29, ...


def world_model_split(ds: FrameDataset, every: int = WORLD_MODEL_HELD_OUT_EVERY
                      ) -> tuple[FrameDataset, FrameDataset]:
    """(train, held out) of the random robot data: every ``every``-th episode is held out.

    The one rule for the world model's held-out figures: anything that scores the world
    model "held out" (the phase's evaluation, the ladder's rung 2, benchmarks) uses it.
    """
    episode = ds.frames.get(keys.EPISODE)
    held = (episode % every) == every - 1
    if not held.any() or held.all():
        return ds, ds
    frames = ds.frames.to_tensordict()
    return FrameDataset(frames[~held], ds.meta), FrameDataset(frames[held], ds.meta)


def world_model_phase(cfg: DictConfig, data: dict[str, Any]) -> dict[str, Any]:
    """Train the latent variable model on random robot data and score it held out."""
    from avid_rl.world_model.evaluate import evaluate_world_model, write_evaluation
    from avid_rl.world_model.train import save_world_model, train_world_model

    phase = Phase(cfg, "world_model")

    def run(out: Path) -> dict[str, Any]:
        train, held = world_model_split(load_dataset(data, "robot_random"))
        model = build_world_model(cfg)
        metrics = train_world_model(model, train, to_plain(cfg.world_model.train), out,
                                    logger=make_logger(cfg.get("logger"), "world_model", out))
        save_world_model(model, out / "model.pt")
        k = min(int(cfg.world_model.train.prediction_k), int(held.frames.get(keys.STEP).max()))
        evaluation = evaluate_world_model(model, held, k=k)
        write_evaluation(evaluation, out / "evaluation")
        scalars = {name: v for name, v in evaluation.items() if not isinstance(v, list)}
        return {"model": str(out / "model.pt"), "train": metrics, "held_out": scalars}

    return phase.ensure(run)


@torch.no_grad()
def encode(world_model: torch.nn.Module, pixels: torch.Tensor, batch: int = 256) -> torch.Tensor:
    """Encoder means of uint8 pixels ``[N, H, W, 3]``, in batches."""
    world_model.eval()
    return torch.cat([world_model.encode(p)[0] for p in pixels.split(batch)])


def classifiers_phase(cfg: DictConfig, data: dict[str, Any], instructions: dict[int, torch.Tensor],
                      world_model: torch.nn.Module, translator: Any = None) -> dict[str, Any]:
    """Fit C_0..C_S: instruction images positive, all other robot images negative.

    Also scores each classifier against the simulator's own labels on the random robot
    frames: the false-positive problem of §IV-A, measured.
    """
    from avid_rl.world_model.classifiers import precision_recall

    phase = Phase(cfg, "classifiers", version=CLASSIFIERS_FORMAT)

    def run(out: Path) -> dict[str, Any]:
        classifiers = build_classifiers(cfg)
        for stage, images in instructions.items():
            classifiers.add_positives(stage, images)
        margin = OmegaConf.select(cfg, "classifier.train.demo_negatives", default=None)
        window = int(OmegaConf.select(cfg, "classifier.train.approach_positives", default=0))
        hold = int(OmegaConf.select(cfg, "classifier.train.hold_positives", default=0))
        if (margin is not None or window > 0 or hold > 0) and translator is not None:
            from avid_rl.translation import (
                approach_positives,
                approach_targets,
                demo_negatives,
                hold_positives,
            )

            demos = instruction_demos(cfg, data)
            if margin is not None:
                for stage, images in demo_negatives(demos, translator, int(margin)).items():
                    classifiers.add_negatives(stage, images)
            decay = float(OmegaConf.select(cfg, "classifier.train.approach_decay", default=1.0))
            scale = float(OmegaConf.select(cfg, "classifier.train.approach_scale",
                                           default=1.0))
            targets = approach_targets(demos, window, decay, scale)
            for stage, images in approach_positives(demos, translator, window).items():
                classifiers.add_positives(stage, images, targets[stage])
            for stage, images in hold_positives(demos, translator, hold).items():
                classifiers.add_positives(stage, images)
        robot = load_dataset(data, "robot_random").frames
        pixels = robot.get(keys.PIXELS).contiguous()
        losses = classifiers.fit(encode=lambda px: encode(world_model, px),
                                 steps=int(cfg.classifier.train.steps), negatives_pool=pixels)
        logger = make_logger(cfg.get("logger"), "classifiers", out)
        for stage, loss in losses.items():
            logger.log_scalar(f"classifiers/loss_stage{stage}", loss, step=0)
        latents = encode(world_model, pixels)
        save_checkpoint(classifiers.state_dict(), out / "classifiers.pt")
        predicates = robot.get(keys.STATE).get("predicates").bool()
        labels = torch.cat([~predicates.any(-1, keepdim=True), predicates], -1)
        threshold = float(cfg.classifier.train.threshold)
        sim_labels = {str(s): precision_recall(classifiers, latents, labels[:, s], s, threshold)
                      for s in range(labels.shape[1])}
        return {"path": str(out / "classifiers.pt"), "vs_simulator_labels": sim_labels}

    return phase.ensure(run)


def human_demos_of(cfg: DictConfig, data: dict[str, Any]) -> dict[str, Any]:
    """The collected sim demos, or the user's own ingested videos (``data.human_demos_path``)."""
    path = OmegaConf.select(cfg, "data.human_demos_path")
    if not path:
        return data
    ds = FrameDataset.load(path)  # FileNotFoundError names the folder
    return {**data, "human_demos": {"path": str(path), "frames": len(ds),
                                    "episodes": int(ds.frames.get(keys.EPISODE).max()) + 1}}


def trained_components(cfg: DictConfig) -> tuple[dict[str, Any], Any, Any, Any]:
    """Data summary, translator, world model and classifiers of ``cfg`` (cached phases)."""
    from avid_rl.world_model.train import load_world_model

    _, data = collect_phase(cfg)
    data = human_demos_of(cfg, data)
    translator = build_translator_from(cfg, translator_phase(cfg, data))
    instr = instructions_phase(cfg, data, translator)
    wm = world_model_phase(cfg, data)
    world_model = load_world_model(wm["model"])
    cl = classifiers_phase(cfg, data, load_instructions(instr), world_model, translator)
    classifiers = build_classifiers(cfg)
    classifiers.load_state_dict(torch.load(cl["path"], weights_only=True))
    return {"data": data, "instructions": instr, "world_model": wm, "classifiers": cl}, \
        translator, world_model, classifiers
