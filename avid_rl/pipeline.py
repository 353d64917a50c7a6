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

from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("avid_rl")

DONE_FILE = "done.json"


def _resolved(cfg: DictConfig, sections: Sequence[str]) -> dict[str, Any]:
    out = {}
    for name in sections:
        node = OmegaConf.select(cfg, name)
        out[name] = (
            OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node
        )
    return out


def phase_key(cfg: DictConfig, sections: Sequence[str]) -> str:
    """A short stable hash of the config ``sections`` a phase's output depends on."""
    blob = json.dumps(_resolved(cfg, sections), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


# Config sections each phase depends on, including everything upstream of it.
PHASE_INPUTS: dict[str, tuple[str, ...]] = {
    "collect": ("seed", "task", "env", "data"),
}
PHASE_INPUTS["translator"] = (*PHASE_INPUTS["collect"], "translator")
PHASE_INPUTS["world_model"] = (*PHASE_INPUTS["collect"], "world_model")


class Phase:
    """A cached pipeline phase: ``run(out_dir)`` is called only when no finished output exists."""

    def __init__(self, cfg: DictConfig, name: str, sections: Sequence[str] | None = None):
        self.name = name
        self.key = phase_key(cfg, sections or PHASE_INPUTS[name])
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


def run_main(cfg: DictConfig) -> dict[str, Any]:
    """The whole pipeline on ``cfg``; returns a summary of what each phase produced."""
    _, data = collect_phase(cfg)
    summary = {"collect": data}
    for name, info in data.items():
        log.info(
            "  %-12s %5d frames, %3d episodes  (%s)",
            name,
            info["frames"],
            info["episodes"],
            info["path"],
        )
    return summary


JOBS: dict[str, Callable[[DictConfig], Any]] = {
    "main": run_main,
    "collect": lambda cfg: collect_phase(cfg)[1],
}


def run_job(cfg: DictConfig) -> Any:
    """Dispatch ``cfg.job`` (default ``main``) with a clear error for unknown names."""
    job = OmegaConf.select(cfg, "job", default="main")
    if job not in JOBS:
        raise ValueError(f"unknown job {job!r}; choose one of {sorted(JOBS)}")
    return JOBS[job](cfg)
