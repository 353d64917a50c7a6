"""Build the paper's Tables I and II (and a bar plot) from a folder of run folders.

    python launch/aggregate.py outputs/multirun/2026-12-13_01-00-00 [--out DIR]

A *run folder* is a Hydra job folder (it holds ``.hydra/config.yaml``) or any folder with a
``results.json`` (schema: docs/architecture.md, "Run results"). Runs whose results say
``status: failed``, and job folders with no ``results.json`` at all (crashed, killed,
never finished), are reported as failed — never dropped. Runs of the same method and
task (several seeds) are pooled: successes and trials add up, and the 95% Wilson
interval is of the pooled proportion.

Writes into ``--out`` (default ``<sweep_dir>/aggregate``): ``table2.md``/``table2.csv``
(per-stage cumulative success), ``table1.md``/``table1.csv`` (assumptions and images
used), ``runs.csv`` (one row per run, with errors), ``success.png`` and ``tables.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from avid_rl.learning.evaluate import PROTOCOL_VERSION
from avid_rl.learning.evaluate import wilson_interval as _wilson

RESULTS_FILE = "results.json"
HYDRA_CONFIG = Path(".hydra") / "config.yaml"
ASSUMPTION_KEYS = ("stage_aware", "human_obs", "robot_obs", "robot_actions")
# Paper order (Table II): human-demo methods, then teleoperated-robot-demo methods.
METHOD_ORDER = ("avid", "full_video", "pixel_space", "tcn", "bco", "bc")
METHOD_LABELS = {"avid": "AVID (ours)", "full_video": "Full-video ablation",
                 "pixel_space": "Pixel-space ablation", "tcn": "TCN", "bco": "BCO",
                 "bc": "Behavioral Cloning"}
SUPERVISION = {"avid": "Human demos", "full_video": "Human demos", "pixel_space": "Human demos",
               "tcn": "Human demos", "bco": "Robot demos", "bc": "Robot demos"}
# Table I of the paper: used when a failed run left no assumptions behind.
PAPER_ASSUMPTIONS = {
    "avid": (True, True, False, False), "full_video": (False, True, False, False),
    "pixel_space": (True, True, False, False), "tcn": (False, True, False, False),
    "bco": (False, False, True, False), "bc": (False, False, True, True)}
TASK_ORDER = ("coffee", "cup_retrieval")
TASK_LABELS = {"coffee": "Coffee making", "cup_retrieval": "Cup retrieval"}


def wilson_interval(successes: int, trials: int) -> tuple[float, float]:
    """95% Wilson interval (avid_rl.learning.evaluate's); no trials: the whole [0, 1]."""
    return _wilson(successes, trials) if trials > 0 else (0.0, 1.0)


@dataclass
class Run:
    """One run folder: its results, or why there are none."""

    path: Path
    method: str
    task: str
    seed: Any
    preset: str
    status: str  # ok | failed | missing
    num_stages: int
    results: dict[str, Any] = field(default_factory=dict)
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def _hydra_config(folder: Path) -> dict[str, Any]:
    path = folder / HYDRA_CONFIG
    if not path.is_file():
        return {}
    try:
        from omegaconf import OmegaConf

        cfg = OmegaConf.load(path)
        return OmegaConf.to_container(cfg, resolve=False)  # type: ignore[return-value]
    except Exception:  # a truncated config still marks a run; its fields stay unknown
        return {}


def _get(d: dict[str, Any], dotted: str, default: Any = None) -> Any:
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            return default
        d = d[part]
    return d


def find_run_folders(root: Path) -> list[Path]:
    """Hydra job folders and folders with a results.json (not nested inside another)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"sweep folder {str(root)!r} does not exist")
    found = {p.parent.parent for p in root.rglob("config.yaml") if p.parent.name == ".hydra"}
    found |= {p.parent for p in root.rglob(RESULTS_FILE)}
    # skip our own outputs and hidden folders (.warm cache jobs, .submitit logs)
    found = {p for p in found if not any(part == "aggregate" or part.startswith(".")
                                         for part in p.relative_to(root).parts)}
    ordered = sorted(found, key=lambda p: (len(p.parts), str(p)))
    keep: list[Path] = []
    for p in ordered:
        if not any(q in p.parents for q in keep):
            keep.append(p)
    return sorted(keep)


def load_run(folder: Path) -> Run:
    """Read one run folder; a missing or unreadable results.json makes it a failed run."""
    cfg = _hydra_config(folder)
    meta = dict(method=str(_get(cfg, "method.name", "?")), task=str(_get(cfg, "task.name", "?")),
                seed=_get(cfg, "seed", "?"), preset=str(_get(cfg, "preset.name", "?")),
                num_stages=int(_get(cfg, "task.num_stages", 0) or 0))
    path = folder / RESULTS_FILE
    if not path.is_file():
        return Run(folder, status="missing", error="no results.json (job crashed or was killed)",
                   **meta)
    try:
        res = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        return Run(folder, status="missing", error=f"unreadable results.json: {err}", **meta)
    meta.update(method=str(res.get("method", meta["method"])),
                task=str(res.get("task", meta["task"])), seed=res.get("seed", meta["seed"]),
                preset=str(res.get("preset", meta["preset"])),
                num_stages=int(res.get("num_stages") or meta["num_stages"]))
    status = res.get("status", "failed")
    error = res.get("error") or ""
    if status == "ok" and len(res.get("successes", [])) != meta["num_stages"]:
        status, error = "failed", (f"results.json has {len(res.get('successes', []))} stage "
                                   f"counts for {meta['num_stages']} stages")
    if status not in ("ok", "failed"):
        status, error = "failed", f"unknown status {status!r}"
    return Run(folder, status=status, results=res, error=str(error), **meta)


def load_runs(root: Path) -> list[Run]:
    """Every run under ``root``."""
    return [load_run(p) for p in find_run_folders(root)]


def _order(values: Iterable[str], preferred: Sequence[str]) -> list[str]:
    values = set(values)
    return [v for v in preferred if v in values] + sorted(values - set(preferred))


@dataclass
class Cell:
    """Pooled runs of one (method, task)."""

    runs: list[Run]

    @property
    def ok_runs(self) -> list[Run]:
        return [r for r in self.runs if r.ok]

    @property
    def failed(self) -> int:
        return len(self.runs) - len(self.ok_runs)

    @property
    def num_stages(self) -> int:
        return max((r.num_stages for r in self.runs), default=0)

    def pooled(self) -> tuple[list[int], int]:
        """(successes per stage, trials) summed over the ok runs."""
        S = self.num_stages
        succ, n = [0] * S, 0
        for r in self.ok_runs:
            n += int(r.results.get("trials", 0))
            for i, k in enumerate(r.results.get("successes", [])[:S]):
                succ[i] += int(k)
        return succ, n

    def mean_images(self, kind: str) -> float | None:
        vals = [r.results.get("images", {}).get(kind) for r in self.ok_runs]
        vals = [v for v in vals if v is not None]
        return sum(vals) / len(vals) if vals else None

    def assumptions(self, method: str) -> tuple[bool, ...] | None:
        for r in self.runs:
            a = r.results.get("assumptions")
            if a and all(k in a for k in ASSUMPTION_KEYS):
                return tuple(bool(a[k]) for k in ASSUMPTION_KEYS)
        return PAPER_ASSUMPTIONS.get(method)


def group(runs: Sequence[Run]) -> dict[tuple[str, str], Cell]:
    cells: dict[tuple[str, str], Cell] = {}
    for r in runs:
        cells.setdefault((r.method, r.task), Cell([])).runs.append(r)
    return cells


def _pct(x: float) -> str:
    return f"{100 * x:.0f}%"


def table2_rows(cells: dict[tuple[str, str], Cell]) -> list[dict[str, Any]]:
    """Long-format Table II: one row per (task, method, stage), failed cells included."""
    rows = []
    methods = _order({m for m, _ in cells}, METHOD_ORDER)
    tasks = _order({t for _, t in cells}, TASK_ORDER)
    for task in tasks:
        for method in methods:
            cell = cells.get((method, task))
            if cell is None:
                continue
            succ, n = cell.pooled()
            status = "ok" if not cell.failed else ("failed" if not cell.ok_runs else "partial")
            for i in range(cell.num_stages):
                lo, hi = wilson_interval(succ[i], n) if n else (None, None)
                rows.append({"task": task, "method": method, "stage": i + 1,
                             "successes": succ[i] if n else None, "trials": n,
                             "success_rate": succ[i] / n if n else None,
                             "wilson_lo": lo, "wilson_hi": hi, "runs_ok": len(cell.ok_runs),
                             "runs_failed": cell.failed, "status": status})
    return rows


def table2_markdown(cells: dict[tuple[str, str], Cell]) -> str:
    """Table II as markdown: success up to and including each stage, per task."""
    methods = _order({m for m, _ in cells}, METHOD_ORDER)
    tasks = _order({t for _, t in cells}, TASK_ORDER)
    stages = {t: max((c.num_stages for (m, tt), c in cells.items() if tt == t), default=0)
              for t in tasks}
    head = ["Supervision", "Method"] + [f"{TASK_LABELS.get(t, t)} S{i + 1}" for t in tasks
                                        for i in range(stages[t])] + ["Runs"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for method in methods:
        row = [SUPERVISION.get(method, "?"), METHOD_LABELS.get(method, method)]
        runs_note = []
        for t in tasks:
            cell = cells.get((method, t))
            if cell is None:
                row += ["—"] * stages[t]
                continue
            succ, n = cell.pooled()
            for i in range(stages[t]):
                if not cell.ok_runs:
                    row.append("**failed**")
                elif i >= cell.num_stages:
                    row.append("—")
                else:
                    lo, hi = wilson_interval(succ[i], n)
                    row.append(f"{_pct(succ[i] / n if n else 0)} ({succ[i]}/{n}) "
                               f"[{_pct(lo)}, {_pct(hi)}]")
            note = f"{len(cell.ok_runs)} ok"
            if cell.failed:
                note += f", {cell.failed} failed"
            runs_note.append(f"{t}: {note}")
        lines.append("| " + " | ".join(row + ["; ".join(runs_note)]) + " |")
    return "\n".join(lines) + "\n"


def table1_rows(cells: dict[tuple[str, str], Cell]) -> list[dict[str, Any]]:
    """Table I: assumptions and images used (mean over ok runs), per method and task."""
    rows = []
    for method in _order({m for m, _ in cells}, METHOD_ORDER):
        for task in _order({t for m, t in cells if m == method}, TASK_ORDER):
            cell = cells[(method, task)]
            a = cell.assumptions(method) or (None,) * 4
            rows.append({"method": method, "task": task, **dict(zip(ASSUMPTION_KEYS, a,
                                                                    strict=True)),
                         "demo": cell.mean_images("demo"),
                         "pretraining": cell.mean_images("pretraining"),
                         "online": cell.mean_images("online"),
                         "runs_ok": len(cell.ok_runs), "runs_failed": cell.failed})
    return rows


def _num(x: float | None) -> str:
    return "failed" if x is None else f"{x:.0f}"


def table1_markdown(cells: dict[tuple[str, str], Cell]) -> str:
    methods = _order({m for m, _ in cells}, METHOD_ORDER)
    tasks = _order({t for _, t in cells}, TASK_ORDER)
    head = ["Method", "Stage-aware", "Human obs", "Robot obs", "Robot actions"]
    for t in tasks:
        head += [f"{TASK_LABELS.get(t, t)} {k}" for k in ("demo", "pretraining", "online")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for method in methods:
        any_cell = next(c for (m, _), c in cells.items() if m == method)
        a = any_cell.assumptions(method) or (None,) * 4
        row = [METHOD_LABELS.get(method, method)] + ["✓" if x else ("?" if x is None else "")
                                                     for x in a]
        for t in tasks:
            cell = cells.get((method, t))
            if cell is None:
                row += ["—"] * 3
            else:
                row += [_num(cell.mean_images(k)) for k in ("demo", "pretraining", "online")]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def runs_rows(runs: Sequence[Run], root: Path) -> list[dict[str, Any]]:
    out = []
    for r in runs:
        out.append({"folder": str(r.path.relative_to(root)) if r.path != root else ".",
                    "method": r.method, "task": r.task, "seed": r.seed, "preset": r.preset,
                    "status": r.status, "trials": r.results.get("trials", 0),
                    "successes": json.dumps(r.results.get("successes", [])),
                    "wall_time_s": r.results.get("wall_time_s"), "error": r.error})
    return out


def write_csv(path: Path, rows: Sequence[dict[str, Any]], header: Sequence[str]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(header))
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def bar_plot(cells: dict[tuple[str, str], Cell], path: Path) -> Path:
    """Grouped bars: per task, success per stage for each method, Wilson error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = _order({t for _, t in cells}, TASK_ORDER)
    methods = _order({m for m, _ in cells}, METHOD_ORDER)
    fig, axes = plt.subplots(1, len(tasks), figsize=(max(8.0, 5.5 * len(tasks)), 4.4),
                             squeeze=False)
    width = 0.8 / max(1, len(methods))
    for ax, task in zip(axes[0], tasks, strict=True):
        S = max((c.num_stages for (m, t), c in cells.items() if t == task), default=0)
        for j, method in enumerate(methods):
            cell = cells.get((method, task))
            if cell is None:
                continue
            xs = [i + (j - (len(methods) - 1) / 2) * width for i in range(S)]
            label = METHOD_LABELS.get(method, method)
            color = f"C{j % 10}"  # one colour per method across the task panels
            if not cell.ok_runs:
                for x in xs:
                    ax.text(x, 0.02, "failed", rotation=90, ha="center", va="bottom",
                            fontsize=7, color="crimson")
                ax.bar(xs, [0.0] * S, width, label=f"{label} (failed)", color=color,
                       edgecolor="crimson")
                continue
            succ, n = cell.pooled()
            rates = [k / n if n else 0.0 for k in succ]
            ci = [wilson_interval(k, n) for k in succ]
            err = [[r - lo for r, (lo, _) in zip(rates, ci, strict=True)],
                   [hi - r for r, (_, hi) in zip(rates, ci, strict=True)]]
            ax.bar(xs, rates, width, yerr=err, capsize=2, label=label, color=color)
            ax.plot(xs, rates, "_", color=color, markersize=8)  # visible even at 0%
        ax.set_xticks(range(S), [f"stage {i + 1}" for i in range(S)])
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("success up to stage (95% Wilson)")
        ax.set_title(TASK_LABELS.get(task, task))
    handles, labels = {}, {}
    for ax in axes[0]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
            labels[lab] = lab
    fig.legend(list(handles.values()), list(labels), fontsize=8, loc="lower center",
               ncol=min(3, max(1, len(labels))), frameon=False)
    fig.tight_layout(rect=(0, 0.14, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def check_protocol(runs: Sequence[Run]) -> None:
    """Refuse to pool runs whose results were written under another evaluation protocol
    (another success rule or trial layout): their rates are not comparable."""
    other = [(r.path, r.results.get("protocol")) for r in runs
             if r.results and r.results.get("protocol") != PROTOCOL_VERSION]
    if other:
        listed = "; ".join(f"{str(p)!r}: protocol {v}" for p, v in other[:5])
        raise ValueError(f"{len(other)} run(s) were evaluated under another protocol than "
                         f"version {PROTOCOL_VERSION} ({listed}); rerun them with this code "
                         f"or aggregate them separately")


def aggregate(root: str | Path, out_dir: str | Path | None = None) -> dict[str, Any]:
    """Read every run under ``root``; write the tables, CSVs and plot; return a summary."""
    root = Path(root)
    runs = load_runs(root)
    if not runs:
        raise FileNotFoundError(f"no run folders (results.json or .hydra/) under {str(root)!r}")
    check_protocol(runs)
    out = Path(out_dir) if out_dir is not None else root / "aggregate"
    out.mkdir(parents=True, exist_ok=True)
    cells = group(runs)
    t2, t1 = table2_markdown(cells), table1_markdown(cells)
    failed = [r for r in runs if not r.ok]
    notes = "".join(f"- **{r.status}**: {r.method}/{r.task}/seed {r.seed} "
                    f"(`{r.path.relative_to(root)}`): {r.error}\n" for r in failed)
    (out / "table2.md").write_text(t2)
    (out / "table1.md").write_text(t1)
    (out / "tables.md").write_text(
        f"# Sweep `{root}`\n\n{len(runs)} runs, {len(failed)} failed.\n\n"
        "## Table II: success up to and including each stage\n\n"
        "Rate (successes/trials) [95% Wilson interval], pooled over seeds.\n\n" + t2 +
        "\n## Table I: assumptions and images used (mean over ok runs)\n\n" + t1 +
        ("\n## Failed runs\n\n" + notes if notes else ""))
    r2 = table2_rows(cells)
    write_csv(out / "table2.csv", r2, ["task", "method", "stage", "successes", "trials",
                                       "success_rate", "wilson_lo", "wilson_hi", "runs_ok",
                                       "runs_failed", "status"])
    r1 = table1_rows(cells)
    write_csv(out / "table1.csv", r1, ["method", "task", *ASSUMPTION_KEYS, "demo",
                                       "pretraining", "online", "runs_ok", "runs_failed"])
    rr = runs_rows(runs, root)
    write_csv(out / "runs.csv", rr, list(rr[0]))
    bar_plot(cells, out / "success.png")
    return {"runs": len(runs), "failed": len(failed), "out_dir": str(out),
            "table2": t2, "table1": t1, "failed_runs": [str(r.path) for r in failed]}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep_dir", type=Path, help="folder holding the run folders")
    ap.add_argument("--out", type=Path, default=None, help="output folder "
                    "(default: <sweep_dir>/aggregate)")
    ap.add_argument("--strict", action="store_true", help="exit 1 if any run failed")
    args = ap.parse_args(argv)
    try:
        summary = aggregate(args.sweep_dir, args.out)
    except FileNotFoundError as err:
        print(f"aggregate: {err}", file=sys.stderr)
        return 2
    print(summary["table2"])
    print(summary["table1"])
    print(f"{summary['runs']} runs, {summary['failed']} failed -> {summary['out_dir']}")
    return 1 if args.strict and summary["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
