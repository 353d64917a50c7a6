"""The one writer of a run's results: ``results.json`` and ``trials.csv``.

Every method (AVID and the comparisons) is evaluated by
:func:`avid_rl.learning.evaluate.evaluate_policy` and its results go through
:func:`build_results` + :func:`write_results` here, so Table II's rows share one schema
(``docs/architecture.md``, "Run results"), one ``trials.csv`` layout and one protocol
version, which ``launch/aggregate.py`` checks before pooling runs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from avid_rl.data.storage import check_writable
from avid_rl.files import atomic_write_text
from avid_rl.learning.evaluate import (
    PROTOCOL_VERSION,
    TRIALS_FILE,
    TrialResult,
    reached_counts,
    wilson_interval,
    write_trials_csv,
)

RESULTS_FILE = "results.json"
ASSUMPTION_KEYS = ("stage_aware", "human_obs", "robot_obs", "robot_actions")


@dataclass
class DataBudget:
    """Images a method used, counted as in Table I of the paper."""

    demo: int = 0
    pretraining: int = 0
    online: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"demo": int(self.demo), "pretraining": int(self.pretraining),
                "online": int(self.online)}


def check_assumptions(assumptions: Mapping[str, Any], method: str) -> dict[str, bool]:
    """The four Table I flags, all present and boolean."""
    missing = [k for k in ASSUMPTION_KEYS if k not in assumptions]
    if missing:
        raise ValueError(f"method {method!r}: assumptions lack {missing} (need {ASSUMPTION_KEYS})")
    extra = sorted(set(assumptions) - set(ASSUMPTION_KEYS))
    if extra:
        raise ValueError(f"method {method!r}: unknown assumptions {extra}")
    return {k: bool(assumptions[k]) for k in ASSUMPTION_KEYS}


def build_results(*, method: str, task: str, preset: str, seed: int, num_stages: int,
                  trials: Sequence[TrialResult], budget: DataBudget,
                  assumptions: Mapping[str, Any], status: str = "ok", error: str | None = None,
                  wall_time_s: float = 0.0, key_presses: Mapping[str, int] | None = None,
                  manual_interventions: int = 0, extra: Mapping[str, Any] | None = None
                  ) -> dict[str, Any]:
    """The ``results.json`` dict from the evaluator's per-trial results."""
    if status not in ("ok", "failed"):
        raise ValueError(f"status must be 'ok' or 'failed', got {status!r}")
    n = len(trials)
    successes = [sum(t.stages_passed >= i for t in trials) for i in range(1, num_stages + 1)]
    kp = {"success": 0, "failure": 0, **dict(key_presses or {})}
    kp["total"] = int(kp["success"]) + int(kp["failure"])
    out = {
        "protocol": PROTOCOL_VERSION,
        "method": method, "task": task, "preset": preset, "seed": int(seed),
        "status": status, "error": error, "num_stages": int(num_stages), "trials": n,
        "successes": successes,
        "success_rate": [s / n if n else 0.0 for s in successes],
        # trials that reached each stage at some step, held or not when left (diagnostic)
        "reached": reached_counts(list(trials), num_stages),
        "wilson_95": [list(wilson_interval(s, n)) for s in successes] if n else [],
        "images": budget.as_dict(), "key_presses": {k: int(v) for k, v in kp.items()},
        "manual_interventions": int(manual_interventions), "wall_time_s": float(wall_time_s),
        "assumptions": check_assumptions(assumptions, method),
        # torch's intra-op threads (config ``threads``; null picks them from the load at
        # start-up): another count changes float sums, and an online loop that retrains
        # follows another path after its first retraining (docs/diagnose.md)
        "threads": torch.get_num_threads(),
    }
    if extra:
        out["extra"] = dict(extra)
    return out


def write_results(out_dir: str | os.PathLike, results: Mapping[str, Any],
                  trials: Sequence[TrialResult]) -> Path:
    """Write ``results.json`` and ``trials.csv`` (one row per trial) atomically."""
    out = check_writable(out_dir)
    write_trials_csv(list(trials), int(results.get("num_stages", 0)), out / TRIALS_FILE)
    return atomic_write_text(out / RESULTS_FILE, json.dumps(results, indent=2, default=str))
