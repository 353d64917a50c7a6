"""Every job of ``avid-rl job=<name>``, and the one table that dispatches them.

``main`` is AVID's pipeline (collect → translate → model → Algorithm 1 → evaluate →
report, :func:`run_avid`) or a comparison method (:func:`avid_rl.methods.run_method`);
``collect``, ``warm``, ``ingest``, ``evaluate``, ``fidelity`` and ``diagnose`` are the
others. The cached phases they build on are in :mod:`avid_rl.runs.phases`. ``avid-rl``
(:mod:`avid_rl.cli`) and the sweep's ``launch/job.py`` both dispatch through
:data:`JOBS` / :func:`run_job`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from avid_rl import keys
from avid_rl.envs.avid_env import make_env
from avid_rl.loggers import make_logger
from avid_rl.runs.components import (
    LatentModel,
    algorithm_cfg,
    build_eval_planner,
    build_planner,
    eval_planner_settings,
    robot_env,
    to_plain,
)
from avid_rl.runs.phases import (
    collect_phase,
    encode,
    load_dataset,
    trained_components,
    translator_phase,
    world_model_phase,
)

log = logging.getLogger("avid_rl")


def run_dir_of(cfg: DictConfig) -> Path:
    """This run's folder: ``cfg.run_dir`` if set, else Hydra's output folder."""
    if cfg.get("run_dir"):
        return Path(cfg.run_dir)
    from hydra.core.hydra_config import HydraConfig

    return Path(HydraConfig.get().runtime.output_dir)


RUN_CONFIG = "config.json"
# what a resumed training may change: how it is evaluated, logged, bounded and where it runs,
# none of which shapes what it has learned (a bigger budget continues the same run)
RESUME_MAY_CHANGE = ("algorithm.eval", "algorithm.progress", "algorithm.budget", "logger",
                     "run_dir", "threads", "device", "job", "cache_dir", "diagnose")


def _flat(tree: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(tree, dict):
        out: dict[str, Any] = {}
        for k, v in tree.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: tree}


def check_resumable(cfg: DictConfig, train_dir: Path) -> None:
    """Refuse to resume ``train_dir``'s checkpoint under other settings, before any work.

    Algorithm 1 resumes a run folder's checkpoint automatically, and that checkpoint holds
    the classifiers, the model and the online data of the config it was made with: a rerun
    in the same ``run_dir`` with, say, another classifier would silently evaluate the old
    one. The first run writes its settings to ``train/config.json``; a later run whose
    settings differ (outside :data:`RESUME_MAY_CHANGE`) gets a :class:`ConfigError` naming
    the keys, and the folder is left as it was."""
    import json

    from avid_rl.files import CHECKPOINT, atomic_write_text
    from avid_rl.runs.phases import option_is_off
    from avid_rl.validate import ConfigError

    def free(key: str) -> bool:
        return any(key == p or key.startswith(p + ".") for p in RESUME_MAY_CHANGE)

    # through JSON, so that what is compared is what is saved (tuples, paths, numbers)
    now = json.loads(json.dumps({k: v for k, v in _flat(to_plain(cfg)).items()
                                 if not free(k)}, default=str))
    saved_path = train_dir / RUN_CONFIG
    if (train_dir / CHECKPOINT).is_file() and saved_path.is_file():
        saved = json.loads(saved_path.read_text())
        # an option newer than the folder, at its off value, changes nothing there
        changed = sorted(k for k in set(saved) | set(now) if saved.get(k) != now.get(k)
                         and not (k not in saved and option_is_off(k, now.get)))
        if changed:
            shown = "; ".join(f"{k}: {saved.get(k)!r} -> {now.get(k)!r}" for k in changed[:6])
            more = f" (and {len(changed) - 6} more)" if len(changed) > 6 else ""
            raise ConfigError(
                f"run_dir {str(train_dir.parent)!r} holds a checkpoint trained with other "
                f"settings, which this run would resume: {shown}{more}",
                hint="pass a new run_dir=..., or delete that folder to start over")
        return
    train_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(saved_path, json.dumps(now, indent=1, sort_keys=True, default=str))


def run_avid(cfg: DictConfig) -> dict[str, Any]:
    """Collect → translate → instructions → model → classifiers → Algorithm 1 → eval → report."""
    from avid_rl.learning.evaluate import evaluate
    from avid_rl.learning.report import write_report
    from avid_rl.learning.stagewise import StageWiseTrainer

    run_dir = run_dir_of(cfg)
    check_resumable(cfg, run_dir / "train")
    summary, _, world_model, classifiers = trained_components(cfg)
    data, instr, wm = summary["data"], summary["instructions"], summary["world_model"]
    algo = algorithm_cfg(cfg)
    # the online loop runs on AVID's TorchRL chain: TransformedEnv(AvidEnv,
    # Compose(LatentEncode, ClassifierReward)) over the modules Algorithm 1 retrains
    env = robot_env(cfg, int(cfg.seed), world_model, classifiers)
    model = LatentModel(world_model, to_plain(cfg.world_model.train), run_dir / "train")
    planner = build_planner(cfg, world_model)
    oracle_kwargs = {}
    if "frames_dir" in cfg.oracle and not Path(cfg.oracle.frames_dir).is_absolute():
        oracle_kwargs["frames_dir"] = str(run_dir / "train" / cfg.oracle.frames_dir)
    oracle = instantiate(cfg.oracle, **oracle_kwargs)
    initial = load_dataset(data, "robot_random").frames.to_tensordict()
    with StageWiseTrainer(env, model, classifiers, planner, oracle, algo, run_dir / "train",
                          initial_data=initial,
                          logger=make_logger(cfg.get("logger"), "algorithm", run_dir / "train")
                          ) as trainer:
        training = trainer.run()
    eval_env = robot_env(cfg, int(cfg.seed) + 1, world_model, classifiers)
    eval_planner = (build_eval_planner(cfg, world_model) if algo.eval.planner_overrides()
                    else planner)
    result = evaluate(eval_env, model, classifiers, eval_planner, algo, run_dir / "eval",
                      training=training, run_dir=run_dir / "train",
                      settings={"planner": eval_planner_settings(cfg)})
    held = wm["held_out"]
    extra = {"instruction images": instr["figure"], "translator": cfg.translator.name,
             "world model (held out)": f"reconstruction PSNR {held['recon_psnr']:.1f} dB; "
             f"{held['k']}-step prediction MSE {held['pred_latent_mse']:.3g} (latent"
             + (f", {held['pred_latent_rel']:.2f} of the latent variance"
                if "pred_latent_rel" in held else "")  # phases cached before it was reported
             + f"), {held['pred_pixel_mse']:.3g} (pixels)"}
    report = write_report(run_dir, result, task=cfg.task.name, extra=extra, config=to_plain(cfg))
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
        assumptions=to_plain(cfg.method.get("assumptions", {})),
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


def eval_lab_cfg(cfg: DictConfig, task_sim: dict[str, Any]) -> DictConfig:
    """``cfg`` with ``task_sim`` over ``task.sim`` (``cfg`` itself when there is none)."""
    if not task_sim:
        return cfg
    out = cfg.copy()
    with open_dict(out):
        out.task.sim = OmegaConf.merge(out.task.get("sim") or {}, task_sim)
    return out


def evaluate_job(cfg: DictConfig) -> dict[str, Any]:
    """``job=evaluate``: evaluate the checkpoint of this run folder's Algorithm 1 training."""
    from avid_rl.learning.evaluate import evaluate_checkpoint
    from avid_rl.learning.report import write_report

    run_dir = Path(OmegaConf.select(cfg, "checkpoint_dir") or run_dir_of(cfg))
    if not (run_dir / "train" / "checkpoint.pt").is_file():
        raise FileNotFoundError(f"no trained checkpoint at {str(run_dir / 'train')!r}; run the "
                                "main job first or set +checkpoint_dir=<run folder>")
    algo = algorithm_cfg(cfg)
    if algo.eval.task_sim and not algo.eval.out:
        raise ValueError("algorithm.eval.task_sim needs algorithm.eval.out: an evaluation in "
                         "another lab must not rewrite the run's own report")
    summary, _, world_model, classifiers = trained_components(cfg)
    model = LatentModel(world_model, to_plain(cfg.world_model.train), run_dir / "train")
    env = robot_env(eval_lab_cfg(cfg, algo.eval.task_sim), int(cfg.seed) + 1, world_model,
                    classifiers)  # loaded in place below
    out = Path(algo.eval.out) if algo.eval.out else run_dir / "eval"
    result = evaluate_checkpoint(run_dir / "train", env, model, classifiers,
                                 build_eval_planner(cfg, world_model), algo, out,
                                 settings={"planner": eval_planner_settings(cfg),
                                           **({"task_sim": dict(algo.eval.task_sim)}
                                              if algo.eval.task_sim else {})})
    if algo.eval.out:  # a second look: the run's own evaluation and report stay
        log.info("per-stage success %s; results: %s", [f"{r:.0%}" for r in result.rates],
                 out / "eval.json")
        return {"eval_json": str(out / "eval.json"), "success_rate": result.rates}
    report = write_report(run_dir, result, task=cfg.task.name, config=to_plain(cfg))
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

    summary, translator, world_model, classifiers = trained_components(cfg)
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
                              sim=dict(cfg.task.get("sim") or {}),
                              shadows=bool(cfg.env.shadows))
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
    """``job=diagnose``: the diagnostic ladder (:mod:`avid_rl.diagnostics.ladder`), into
    this run's folder, running AVID's main job (:func:`run_avid`) for its AVID rungs."""
    from avid_rl.diagnostics.ladder import diagnose_job as run_ladder

    return run_ladder(cfg, run_dir_of(cfg), run_avid=run_avid)


def collect_job(cfg: DictConfig) -> dict[str, Any]:
    """``job=collect``: record the four datasets (the cached collect phase); its summary."""
    return collect_phase(cfg)[1]


def warm_job(cfg: DictConfig) -> dict[str, Any]:
    """``job=warm``: build every cached phase that several methods share (collect, the
    translator and the world model), so a parallel sweep's jobs only ever read them."""
    _, data = collect_phase(cfg)
    return {"collect": data, "translator_phase": translator_phase(cfg, data),
            "world_model_phase": world_model_phase(cfg, data)}


JOBS: dict[str, Callable[[DictConfig], Any]] = {
    "main": run_main,
    "diagnose": diagnose_job,
    "collect": collect_job,
    "warm": warm_job,
    "ingest": ingest_job,
    "evaluate": evaluate_job,
    "fidelity": fidelity_job,
}


def run_job(cfg: DictConfig, *, validate: bool = True) -> Any:
    """Validate the whole config, then dispatch ``cfg.job`` (default ``main``).

    ``validate=False`` skips the up-front checks (the dry build of every section, the
    writable cache): ``launch/job.py`` runs a sweep's ``job=warm`` and its comparison
    methods' jobs that way, so a bad method config still ends in a ``failed``
    results.json (``method.raise_errors=false``) instead of a crashed job.
    """
    from avid_rl.validate import ConfigError, check_writable_folder, validate_config

    job = OmegaConf.select(cfg, "job", default="main")
    if job not in JOBS:
        raise ConfigError(f"unknown job {job!r}; choose one of {sorted(JOBS)}")
    if validate:
        if job == "diagnose":
            from avid_rl.diagnostics.ladder import check_diagnose_config

            check_diagnose_config(cfg)
        validate_config(cfg)  # every section, whatever the job reads: bad values fail here
        check_writable_folder(cfg.cache_dir, "cache_dir")
    from avid_rl.threads import configure_threads

    n = configure_threads(OmegaConf.select(cfg, "threads", default=None))
    log.info("%s: %d intra-op thread(s)", job, n)
    return JOBS[job](cfg)
