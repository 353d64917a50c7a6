"""One sweep job: ``avid-rl``'s config, dispatched through :data:`avid_rl.jobs.JOBS`.

    python launch/job.py method=bc task=coffee preset=smoke
    python launch/job.py -m method=avid,bc,tcn +launcher=submitit_local

``job=warm`` builds the cached phases the methods share (collect, translator, world
model). ``method=avid`` (or any other ``job=`` than ``main``) runs exactly as ``avid-rl``
does; every other method's main job goes to :func:`avid_rl.methods.run_method`, which loads
the collected datasets through the cached collect phase and writes ``results.json`` +
``trials.csv`` into the job's run folder. ``job=warm`` and the comparison methods' main
jobs skip ``avid-rl``'s up-front validation (``run_job(..., validate=False)``), so a bad
method config ends as a ``failed`` results.json in the sweep's tables. ``launch/sweep.py``
uses this entry point so the comparison sweep does not depend on how ``avid-rl``
dispatches.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig, OmegaConf

from avid_rl import config_dir


def run(cfg: DictConfig) -> object:
    """Dispatch one job through :func:`avid_rl.jobs.run_job` (validated for AVID and the
    other jobs; not for ``job=warm`` and the comparison methods' main jobs)."""
    from avid_rl.jobs import run_job

    method = OmegaConf.select(cfg, "method.name", default="avid")
    job = OmegaConf.select(cfg, "job", default="main")
    unchecked = job == "warm" or (job == "main" and method != "avid")
    return run_job(cfg, validate=not unchecked)


@hydra.main(config_path=config_dir(), config_name="config", version_base="1.3")
def _app(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    sys.exit(_app())
