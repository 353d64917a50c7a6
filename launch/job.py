"""One sweep job: ``avid-rl``'s config, dispatched on ``method.name``.

    python launch/job.py method=bc task=coffee preset=smoke
    python launch/job.py -m method=avid,bc,tcn +launcher=submitit_local

``job=warm`` builds the cached phases the methods share (collect, translator, world
model). ``method=avid`` (or any other ``job=`` than ``main``) runs the pipeline exactly as
``avid-rl`` does; every other method goes to :func:`avid_rl.methods.run_method`, which loads
the collected datasets through the pipeline's cached collect phase and writes
``results.json`` + ``trials.csv`` into the job's run folder. ``launch/sweep.py`` uses this
entry point so the comparison sweep does not depend on how the main job dispatches.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig, OmegaConf

from avid_rl.cli import config_dir

SHARED_PHASES = ("translator_phase", "world_model_phase")  # (cfg, data) -> summary


def warm(cfg: DictConfig) -> dict[str, object]:
    """``job=warm``: build every cached phase that several methods share (collect, then
    the translator and world model when the pipeline has them), so a parallel sweep's
    jobs only ever read them."""
    from avid_rl import pipeline

    _, data = pipeline.collect_phase(cfg)
    out: dict[str, object] = {"collect": data}
    for name in SHARED_PHASES:
        fn = getattr(pipeline, name, None)
        if fn is not None:
            out[name] = fn(cfg, data)
    return out


def run(cfg: DictConfig) -> object:
    """Dispatch one job: the pipeline for AVID and phases, ``run_method`` otherwise."""
    method = OmegaConf.select(cfg, "method.name", default="avid")
    job = OmegaConf.select(cfg, "job", default="main")
    if job == "warm":
        return warm(cfg)
    if method == "avid" or job != "main":
        from avid_rl.pipeline import run_job

        return run_job(cfg)
    from avid_rl.methods import run_method

    return run_method(cfg)


@hydra.main(config_path=config_dir(), config_name="config", version_base="1.3")
def _app(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    sys.exit(_app())
