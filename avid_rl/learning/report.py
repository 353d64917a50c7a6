"""The run report: one markdown page a person reads after the main job.

``write_report(run_dir, result)`` writes ``report.md`` with the Table II-style success table
(95% Wilson intervals), the supervision used in training (key presses by outcome, online
images, manual interventions, wall time), the evaluation counters, and links to the
feedback plot, rollout videos and raw CSVs. Links are relative, so the folder can be moved.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from avid_rl.files import atomic_write_text
from avid_rl.learning.evaluate import EvalResult, format_stage_ends, format_table


def _rel(path: str | os.PathLike, base: Path) -> str:
    try:
        return os.path.relpath(Path(path).resolve(), base.resolve())
    except ValueError:
        return str(path)


def _fmt_time(seconds: float | None) -> str:
    if seconds is None:
        return "n/a"
    seconds = float(seconds)
    return f"{seconds:.1f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


def write_report(run_dir: str | os.PathLike, result: EvalResult, task: str = "task",
                 method: str = "AVID (ours)", extra: dict[str, Any] | None = None,
                 config: dict[str, Any] | None = None) -> Path:
    """Write ``<run_dir>/report.md`` from an evaluation result; return its path."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    tr = result.training
    lines = [f"# AVID report: {task}", ""]
    lines += ["## Success (evaluation, no feedback)", "", format_table({method: result}, task=task)]
    lines += [f"Trials: {len(result.trials)} (seeds {result.trials[0].seed}…"
              f"{result.trials[-1].seed}); evaluation wall time {_fmt_time(result.wall_s)}; "
              f"unrecoverable trials: {sum(t.unrecoverable for t in result.trials)}. "
              f"Reached at some step, held or not when left (per stage): "
              f"{', '.join(map(str, result.reached))}.", ""]
    ends = format_stage_ends(result)
    if ends:
        lines += ["How each trial left each stage it entered (a stop on a stage never reached "
                  "is a false stop of its classifier):", "", ends]
        if "stage_ends_png" in result.files:
            lines += [f"![how the trials left each stage]"
                      f"({_rel(result.files['stage_ends_png'], run_dir)})", ""]
    lines += ["## Supervision and data used in training", "",
              "| quantity | value |", "|---|---|"]
    presses = tr.get("queries")
    lines.append(f"| feedback queries (key presses) | {presses if presses is not None else 'n/a'}"
                 f" (success {tr.get('queries_success', 'n/a')}, failure "
                 f"{tr.get('queries_failure', 'n/a')}) |")
    if tr.get("oracle"):
        lines.append(f"| oracle | {tr['oracle']} |")
    for key, label in [("online_images", "online images"), ("attempts", "stage attempts"),
                       ("passes", "full passes (forward + reverse)"),
                       ("manual_interventions", "manual interventions"),
                       ("retrains", "retrainings"), ("done_reason", "stopped because")]:
        if key in tr:
            lines.append(f"| {label} | {tr[key]} |")
    if "wall_time_s" in tr:
        lines.append(f"| training wall time | {_fmt_time(tr['wall_time_s'])} |")
    for k, v in (extra or {}).items():
        lines.append(f"| {k} | {v} |")
    lines.append("")
    files = result.files
    if "feedback_png" in files:
        lines += ["## Feedback during training (Fig. 5 analogue)", "",
                  f"![feedback]({_rel(files['feedback_png'], run_dir)})", "",
                  "Proportions of feedback types over robot stage attempts, smoothed over the "
                  "last ten attempts; *no feedback* = the classifier stayed below α and the "
                  "robot reset itself.", ""]
    if "attempt_peaks_png" in files:
        lines += [f"![highest goal score per attempt]({_rel(files['attempt_peaks_png'], run_dir)})",
                  "", "The highest goal-classifier score each forward attempt reached, per stage "
                  "(dotted: α): below α the loop asks nothing.", ""]
    if "labels_png" in files:
        lines += [f"![the frames the person labelled]({_rel(files['labels_png'], run_dir)})",
                  "", "The frames the person labelled, per stage (the last of each kind): "
                  "green, a \"yes\" (a goal image of C_stage); red, a \"no\" (a labelled "
                  "negative).", ""]
    videos = sorted(k for k in files if k.startswith("video_"))
    if videos:
        lines += ["## Rollouts", ""]
        for k in videos:
            t = result.trials[int(k.split("_")[1])]
            lines.append(f"- [trial {t.trial}]({_rel(files[k], run_dir)}): "
                         f"{t.stages_passed}/{result.num_stages} stages, {t.steps} steps, "
                         f"tries per stage {t.tries}")
        lines.append("")
    lines += ["## Raw files", ""]
    for k in ("trials_csv", "eval_json", "table_md", "queries_csv"):
        if k in files:
            lines.append(f"- `{k}`: [{Path(files[k]).name}]({_rel(files[k], run_dir)})")
    for name in ("queries.jsonl", "attempts.jsonl", "queries.csv"):
        if (run_dir / name).is_file():
            lines.append(f"- [{name}]({name})")
    if config:
        lines += ["", "## Configuration", "", "```text"]
        lines += [f"{k}: {v}" for k, v in config.items()]
        lines.append("```")
    path = run_dir / "report.md"
    return atomic_write_text(path, "\n".join(lines) + "\n")
