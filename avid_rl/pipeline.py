"""The main job: collect → translate → model → Algorithm 1 → evaluate → report.

Each phase's output is cached under ``cfg.cache_dir/<phase>/<key>``, where the key hashes
exactly the config sections the phase depends on (its own and its inputs'). A rerun, or a
run that shares a phase with an earlier one (a different planner, say), reuses the
output instead of recomputing it. A phase folder counts only once its ``done.json`` is
written, so an interrupted phase is redone, never half-reused.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from avid_rl import keys
from avid_rl.agent import (
    LatentModel,
    SimRobot,
    algorithm_cfg,
    build_classifiers,
    build_planner,
    build_world_model,
    plain,
)
from avid_rl.data.storage import FrameDataset
from avid_rl.envs.avid_env import make_env

log = logging.getLogger("avid_rl")

DONE_FILE = "done.json"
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


def phase_key(cfg: DictConfig, sections: Sequence[str]) -> str:
    """A short stable hash of the config ``sections`` a phase's output depends on, and of
    the lab's version (every phase is downstream of data recorded in the lab)."""
    from avid_rl.sim import SIM_VERSION

    blob = json.dumps({**_resolved(cfg, sections), "sim_version": SIM_VERSION},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


# Config sections each phase depends on, including everything upstream of it.
PHASE_INPUTS: dict[str, tuple[str, ...]] = {
    "collect": ("seed", "task", "env", "data"),
}
PHASE_INPUTS["translator"] = (*PHASE_INPUTS["collect"], "translator")
PHASE_INPUTS["world_model"] = (*PHASE_INPUTS["collect"], "world_model")
PHASE_INPUTS["classifiers"] = (*PHASE_INPUTS["translator"], "world_model", "classifier")


class Phase:
    """A cached pipeline phase: ``run(out_dir)`` is called only when no finished output exists."""

    def __init__(self, cfg: DictConfig, name: str, sections: Sequence[str] | None = None,
                 version: int = 1):
        self.name = name
        self.key = phase_key(cfg, sections or PHASE_INPUTS[name])
        if version != 1:  # a new on-disk format: never reuse the old one
            self.key = hashlib.sha256(f"{self.key}-v{version}".encode()).hexdigest()[:12]
        self.dir = Path(cfg.cache_dir) / name / f"{cfg.task.name}-{self.key}"

    @property
    def done(self) -> bool:
        return (self.dir / DONE_FILE).is_file()

    def summary(self) -> dict[str, Any]:
        return json.loads((self.dir / DONE_FILE).read_text())

    def ensure(self, run: Callable[[Path], dict[str, Any]]) -> dict[str, Any]:
        if self.done:
            log.info("%s: reusing %s", self.name, self.dir)
            return self.summary()
        self.dir.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        log.info("%s: running -> %s", self.name, self.dir)
        summary = {**run(self.dir), "wall_time_s": time.perf_counter() - start}
        tmp = self.dir / (DONE_FILE + ".tmp")
        tmp.write_text(json.dumps(summary, indent=2, default=str))
        tmp.replace(self.dir / DONE_FILE)
        return summary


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
    return FrameDataset.load(data[name]["path"])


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
        train_cyclegan(human, robot, plain(cfg.translator), out, device=cfg.device)
        return {"name": name, "checkpoint": str(out), "human_images": human.shape[0],
                "robot_images": robot.shape[0]}

    return phase.ensure(run)


def build_translator_from(cfg: DictConfig, summary: dict[str, Any]) -> Any:
    from avid_rl.translation import build_translator

    tcfg = plain(cfg.translator)
    if summary.get("checkpoint"):
        tcfg["checkpoint"] = summary["checkpoint"]
    return build_translator(tcfg)


def instructions_phase(cfg: DictConfig, data: dict[str, Any], translator: Any) -> dict[str, Any]:
    """Translate the human demos and keep their stage frames (the instruction images)."""
    from avid_rl.translation import instruction_images, save_instruction_figure

    phase = Phase(cfg, "instructions", PHASE_INPUTS["translator"])

    def run(out: Path) -> dict[str, Any]:
        demos = load_dataset(data, "human_demos").frames.to_tensordict()
        images = instruction_images(demos, translator)
        torch.save({str(k): v for k, v in images.items()}, out / "instructions.pt")
        episodes = sorted(set(demos.get(keys.EPISODE).tolist()))[:3]
        fig = save_instruction_figure(demos, translator, out / "instructions.png",
                                      episodes=episodes)
        return {"path": str(out / "instructions.pt"), "figure": str(fig),
                "per_stage": {str(k): int(v.shape[0]) for k, v in images.items()}}

    return phase.ensure(run)


def load_instructions(summary: dict[str, Any]) -> dict[int, torch.Tensor]:
    images = torch.load(summary["path"], weights_only=True)
    return {int(k): v for k, v in images.items()}


def _split_episodes(ds: FrameDataset, every: int = 10) -> tuple[FrameDataset, FrameDataset]:
    """Hold out every ``every``-th episode (for evaluation only)."""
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
        train, held = _split_episodes(load_dataset(data, "robot_random"))
        model = build_world_model(cfg)
        metrics = train_world_model(model, train, plain(cfg.world_model.train), out)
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
        if margin is not None and translator is not None:
            from avid_rl.translation import demo_negatives

            demos = load_dataset(data, "human_demos").frames.to_tensordict()
            for stage, images in demo_negatives(demos, translator, int(margin)).items():
                classifiers.add_negatives(stage, images)
        robot = load_dataset(data, "robot_random").frames
        pixels = robot.get(keys.PIXELS).contiguous()
        classifiers.fit(encode=lambda px: encode(world_model, px),
                        steps=int(cfg.classifier.train.steps), negatives_pool=pixels)
        latents = encode(world_model, pixels)
        torch.save(classifiers.state_dict(), out / "classifiers.pt")
        predicates = robot.get(keys.STATE).get("predicates").bool()
        labels = torch.cat([~predicates.any(-1, keepdim=True), predicates], -1)
        threshold = float(cfg.classifier.train.threshold)
        sim_labels = {str(s): precision_recall(classifiers, latents, labels[:, s], s, threshold)
                      for s in range(labels.shape[1])}
        return {"path": str(out / "classifiers.pt"), "vs_simulator_labels": sim_labels}

    return phase.ensure(run)


def run_dir_of(cfg: DictConfig) -> Path:
    """This run's folder: ``cfg.run_dir`` if set, else Hydra's output folder."""
    if cfg.get("run_dir"):
        return Path(cfg.run_dir)
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


def run_avid(cfg: DictConfig) -> dict[str, Any]:
    """Collect → translate → instructions → model → classifiers → Algorithm 1 → eval → report."""
    from avid_rl.learning.evaluate import evaluate
    from avid_rl.learning.report import write_report
    from avid_rl.learning.stagewise import StageWiseTrainer

    run_dir = run_dir_of(cfg)
    summary, _, world_model, classifiers = _trained_components(cfg)
    data, instr, wm = summary["data"], summary["instructions"], summary["world_model"]
    algo = algorithm_cfg(cfg)
    env = SimRobot(make_env(cfg, "robot", seed=int(cfg.seed)))
    model = LatentModel(world_model, plain(cfg.world_model.train), run_dir / "train")
    planner = build_planner(cfg, world_model)
    oracle_kwargs = {}
    if "frames_dir" in cfg.oracle and not Path(cfg.oracle.frames_dir).is_absolute():
        oracle_kwargs["frames_dir"] = str(run_dir / "train" / cfg.oracle.frames_dir)
    oracle = instantiate(cfg.oracle, **oracle_kwargs)
    initial = load_dataset(data, "robot_random").frames.to_tensordict()
    with StageWiseTrainer(env, model, classifiers, planner, oracle, algo, run_dir / "train",
                          initial_data=initial) as trainer:
        training = trainer.run()
    eval_env = SimRobot(make_env(cfg, "robot", seed=int(cfg.seed) + 1))
    result = evaluate(eval_env, model, classifiers, planner, algo, run_dir / "eval",
                      training=training, run_dir=run_dir / "train")
    held = wm["held_out"]
    extra = {"instruction images": instr["figure"], "translator": cfg.translator.name,
             "world model (held out)": f"reconstruction PSNR {held['recon_psnr']:.1f} dB; "
             f"{held['k']}-step prediction MSE {held['pred_latent_mse']:.3g} (latent), "
             f"{held['pred_pixel_mse']:.3g} (pixels)"}
    report = write_report(run_dir, result, task=cfg.task.name, extra=extra, config=plain(cfg))
    write_results(cfg, run_dir, result, data, training)
    log.info("AVID on %s: per-stage success %s", cfg.task.name,
             [f"{r:.0%}" for r in result.rates])
    log.info("report: %s", report)
    return {"report": str(report), "success_rate": result.rates, "training": training}


def write_results(cfg: DictConfig, run_dir: Path, result: Any, data: dict[str, Any],
                  training: dict[str, Any]) -> Path:
    """AVID's ``results.json`` + ``trials.csv``, through the one results writer."""
    from avid_rl.runs.results import DataBudget, build_results
    from avid_rl.runs.results import write_results as write

    pretraining = data["human_random"]["frames"] + data["robot_random"]["frames"]
    results = build_results(
        method=cfg.method.name, task=cfg.task.name, preset=cfg.preset.name,
        seed=int(cfg.seed), num_stages=int(result.num_stages), trials=result.trials,
        budget=DataBudget(demo=data["human_demos"]["frames"], pretraining=pretraining,
                          online=int(training.get("online_images", 0))),
        assumptions=plain(cfg.method.get("assumptions", {})),
        wall_time_s=float(training.get("wall_time_s", 0.0)) + float(result.wall_s),
        key_presses={"success": int(training.get("queries_success", 0)),
                     "failure": int(training.get("queries_failure", 0))},
        manual_interventions=int(training.get("manual_interventions", 0)),
        extra={"translator": cfg.translator.name})
    return write(run_dir, results, result.trials)


def run_main(cfg: DictConfig) -> dict[str, Any]:
    """The main job for ``cfg.method``: AVID's pipeline or one of the comparisons."""
    if cfg.method.name == "avid":
        return run_avid(cfg)
    from avid_rl.methods import run_method

    return run_method(cfg, run_dir_of(cfg))


def human_demos_of(cfg: DictConfig, data: dict[str, Any]) -> dict[str, Any]:
    """The collected sim demos, or the user's own ingested videos (``data.human_demos_path``)."""
    path = OmegaConf.select(cfg, "data.human_demos_path")
    if not path:
        return data
    ds = FrameDataset.load(path)  # FileNotFoundError names the folder
    return {**data, "human_demos": {"path": str(path), "frames": len(ds),
                                    "episodes": int(ds.frames.get(keys.EPISODE).max()) + 1}}


def ingest_job(cfg: DictConfig) -> dict[str, Any]:
    """``job=ingest ingest.videos=DIR ingest.stages=FILE``: real videos → a demo dataset."""
    from avid_rl.data.video import ingest_videos

    ing = cfg.ingest
    if not ing.videos or not ing.stages:
        raise ValueError("job=ingest needs ingest.videos=<folder> and ingest.stages=<yaml/json>")
    out = Path(ing.out or Path(cfg.cache_dir) / "ingested" / Path(ing.videos).name)
    frames = ingest_videos(ing.videos, ing.stages, out, image_size=int(cfg.env.image_size))
    log.info("ingested %d frames into %s; use it with data.human_demos_path=%s",
             frames.shape[0], out, out)
    return {"path": str(out), "frames": int(frames.shape[0])}


def _trained_components(cfg: DictConfig) -> tuple[dict[str, Any], Any, Any, Any]:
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


def evaluate_job(cfg: DictConfig) -> dict[str, Any]:
    """``job=evaluate``: evaluate the checkpoint of this run folder's Algorithm 1 training."""
    from avid_rl.learning.evaluate import evaluate_checkpoint
    from avid_rl.learning.report import write_report

    run_dir = Path(OmegaConf.select(cfg, "checkpoint_dir") or run_dir_of(cfg))
    if not (run_dir / "train" / "checkpoint.pt").is_file():
        raise FileNotFoundError(f"no trained checkpoint at {str(run_dir / 'train')!r}; run the "
                                "main job first or set +checkpoint_dir=<run folder>")
    summary, _, world_model, classifiers = _trained_components(cfg)
    algo = algorithm_cfg(cfg)
    model = LatentModel(world_model, plain(cfg.world_model.train), run_dir / "train")
    env = SimRobot(make_env(cfg, "robot", seed=int(cfg.seed) + 1))
    result = evaluate_checkpoint(run_dir / "train", env, model, classifiers,
                                 build_planner(cfg, world_model), algo, run_dir / "eval")
    report = write_report(run_dir, result, task=cfg.task.name, config=plain(cfg))
    write_results(cfg, run_dir, result, summary["data"], result.training)
    log.info("per-stage success %s; report: %s", [f"{r:.0%}" for r in result.rates], report)
    return {"report": str(report), "success_rate": result.rates}


def fidelity_job(cfg: DictConfig) -> dict[str, Any]:
    """``job=fidelity``: score identity / this run's translator / oracle on held-out demos.

    Held-out human demos (new seeds) are re-rendered as the robot in the very same state
    (the paired oracle); each translator is scored by per-pixel L1 and PSNR against those
    renders, and by how often the stage classifiers put its output in the same stage.
    """
    from avid_rl.data.collect import ScriptedPolicy, record_episode
    from avid_rl.data.preview import image_grid
    from avid_rl.translation import IdentityTranslator, fidelity_report
    from avid_rl.translation.translators import OracleTranslator

    summary, translator, world_model, classifiers = _trained_components(cfg)
    env = make_env(cfg, "human")
    episodes = []
    for i in range(int(cfg.fidelity.episodes)):
        seed = 7_000_000 + int(cfg.seed) * 1000 + i
        policy = ScriptedPolicy(cfg.task.name, "human", seed, float(cfg.data.scripted_noise))
        episodes.append(record_episode(env, policy, int(cfg.task.demo_steps), seed,
                                       stop_on_success=True, record_actions=False))
    frames = torch.cat(episodes)
    human = frames.get(keys.PIXELS)
    oracle = OracleTranslator(cfg.task.name, image_size=int(cfg.env.image_size),
                              **dict(cfg.task.get("sim") or {}))
    paired = oracle.translate_frames(frames)

    def stage_of(pixels: torch.Tensor) -> torch.Tensor:
        latent = encode(world_model, pixels)
        probs = torch.stack([classifiers.prob(latent, s) for s in
                             range(int(cfg.task.num_stages) + 1)], -1)
        return probs.argmax(-1)

    translators = {"identity": IdentityTranslator(), cfg.translator.name: translator,
                   "oracle": lambda px: paired}
    run_dir = run_dir_of(cfg)
    rows = fidelity_report(human, paired, translators, run_dir / "fidelity.csv",
                           classifier=stage_of, batch_size=human.shape[0])
    idx = torch.linspace(0, human.shape[0] - 1, 8).long()
    with torch.no_grad():
        shown = [human[idx], translator(human[idx]) if callable(translator) else human[idx],
                 paired[idx]]
    import imageio.v3 as iio

    grid = image_grid(torch.stack(shown).numpy()).repeat(2, 0).repeat(2, 1)
    iio.imwrite(run_dir / "fidelity.png", grid)
    for row in rows:
        log.info("fidelity %-10s L1 %.4f  PSNR %.2f dB  stage agreement %s", row["translator"],
                 row["l1"], row["psnr_db"], row["stage_agreement"])
    return {"csv": str(run_dir / "fidelity.csv"), "rows": rows}


def diagnose_job(cfg: DictConfig) -> dict[str, Any]:
    """``job=diagnose``: the diagnostic ladder (:mod:`avid_rl.diagnostics.ladder`)."""
    from avid_rl.diagnostics.ladder import diagnose_job as run_ladder

    return run_ladder(cfg)


JOBS: dict[str, Callable[[DictConfig], Any]] = {
    "main": run_main,
    "diagnose": diagnose_job,
    "collect": lambda cfg: collect_phase(cfg)[1],
    "ingest": ingest_job,
    "evaluate": evaluate_job,
    "fidelity": fidelity_job,
}


def run_job(cfg: DictConfig) -> Any:
    """Validate the whole config, then dispatch ``cfg.job`` (default ``main``)."""
    from avid_rl.validate import ConfigError, check_writable_folder, validate_config

    job = OmegaConf.select(cfg, "job", default="main")
    if job not in JOBS:
        raise ConfigError(f"unknown job {job!r}; choose one of {sorted(JOBS)}")
    if job == "diagnose":
        from avid_rl.diagnostics.ladder import check_diagnose_config

        check_diagnose_config(cfg)
    validate_config(cfg)  # every section, whatever the job reads: bad values fail here
    check_writable_folder(cfg.cache_dir, "cache_dir")
    return JOBS[job](cfg)
