"""``avid-rl``: the Hydra entry point of the main job and its sub-jobs.

``avid-rl`` with no overrides runs the whole pipeline on the coffee task at the ``quick``
preset. ``job=<name>`` runs another job (see :data:`avid_rl.jobs.JOBS`), e.g.
``avid-rl job=collect task=cup_retrieval preset=paper``.
"""

from __future__ import annotations

import os
import sys

import hydra
from omegaconf import DictConfig

from avid_rl import config_dir


@hydra.main(config_path=config_dir(), config_name="config", version_base="1.3")
def _app(cfg: DictConfig) -> None:
    from avid_rl.jobs import run_job
    from avid_rl.validate import ConfigError

    try:
        result = run_job(cfg)
    except (ConfigError, FileNotFoundError) as err:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        hint = getattr(err, "hint", None)
        print(f"avid-rl: error: {err}" + (f"\n  hint: {hint}" if hint else ""),
              file=sys.stderr)
        print("  (HYDRA_FULL_ERROR=1 shows the traceback)", file=sys.stderr)
        sys.exit(2)
    if isinstance(result, dict) and result.get("report"):
        rates = ", ".join(f"{r:.0%}" for r in result.get("success_rate", []))
        print(f"\navid-rl {cfg.job} done: {cfg.method.name} on {cfg.task.name} "
              f"({cfg.preset.name} preset); per-stage success [{rates}]")
        print(f"report: {result['report']}")


def main() -> None:
    """Console script ``avid-rl``."""
    _app()


if __name__ == "__main__":
    sys.exit(main())
