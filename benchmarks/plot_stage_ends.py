"""How the trials of several evaluations left each stage, side by side (one panel a stage).

Each argument is ``LABEL=EVAL``, where EVAL is an evaluation's folder (its ``eval.json``,
written by AVID's evaluation or ``job=evaluate``). Prints per evaluation and stage the
counts of :data:`avid_rl.learning.evaluate.STAGE_END_ROWS` and writes the picture:

    PYTHONPATH=. .venv/bin/python benchmarks/plot_stage_ends.py --out ends.png \\
        before=outputs/runs/a/eval after=outputs/runs/b/eval

An ``eval.json`` written before the evaluation recorded how each stage ended (protocol 2)
has no ``stage_ends``; it is refused by name.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from avid_rl.learning.evaluate import STAGE_END_ROWS, plot_stage_ends


def read_stage_ends(folder: Path) -> list[dict[str, int]]:
    """The evaluation's per-stage counts (``eval.json``'s ``stage_ends``)."""
    path = folder / "eval.json"
    if not path.is_file():
        raise SystemExit(f"no eval.json in {folder} (is it an evaluation's folder?)")
    ends = json.loads(path.read_text()).get("stage_ends")
    if ends is None:
        raise SystemExit(f"{path} has no stage_ends: written before the evaluation recorded "
                         "how each stage ended; evaluate the run again (job=evaluate)")
    return ends


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("evals", nargs="+", help="LABEL=EVAL_FOLDER")
    parser.add_argument("--out", type=Path, default=Path("stage_ends.png"))
    parser.add_argument("--title", default="How the trials left each stage")
    args = parser.parse_args()
    print("command:", " ".join([".venv/bin/python", *sys.argv]), flush=True)
    runs = {}
    for item in args.evals:
        label, sep, folder = item.partition("=")
        if not sep or not folder:
            raise SystemExit(f"expected LABEL=EVAL_FOLDER, got {item!r}")
        runs[label] = read_stage_ends(Path(folder))
    for label, counts in runs.items():
        for i, c in enumerate(counts):
            if sum(c.values()):
                print(f"{label} stage {i + 1}: " + ", ".join(
                    f"{row} {c[row]}" for row in STAGE_END_ROWS if c[row]))
    print("wrote", plot_stage_ends(runs, args.out, title=args.title))


if __name__ == "__main__":
    main()
