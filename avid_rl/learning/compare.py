"""Two evaluations on the same trial seeds, compared trial by trial.

A trial is a function of its seed (:func:`avid_rl.learning.evaluate.run_policy_trial`), so
two evaluations on the same seeds differ only where the thing they vary (the checkpoint,
the predicate that scores, a planner setting) changed a trial. Per stage this counts the
trials both pass, only one passes and neither passes, and gives McNemar's exact test on
the trials only one passes: is the difference more than the spread between paired trials?

Command: ``python -m avid_rl.learning.compare <eval folder or trials.csv> <another>``.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

from avid_rl.learning.evaluate import TRIALS_FILE


@dataclass(frozen=True)
class StageComparison:
    """Stage ``stage`` over the shared seeds: passed by both, by A only, by B only, neither."""

    stage: int
    both: int
    only_a: int
    only_b: int
    neither: int
    p_value: float  # McNemar's exact two-sided test on only_a vs only_b

    @property
    def a(self) -> int:
        return self.both + self.only_a

    @property
    def b(self) -> int:
        return self.both + self.only_b


@dataclass(frozen=True)
class Comparison:
    """What :func:`compare_evaluations` found; ``identical`` trials also took the same steps."""

    seeds: int
    identical: int
    stages: list[StageComparison]


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value: the discordant trials as fair coin flips."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"counts must be >= 0, got {only_a}, {only_b}")
    n = only_a + only_b
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(only_a, only_b) + 1)) / 2**n
    return min(1.0, 2.0 * tail)


def read_trials(path: str | os.PathLike) -> dict[int, dict[str, str]]:
    """An evaluation's ``trials.csv`` (or the folder holding it), rows keyed by trial seed."""
    p = Path(path)
    if p.is_dir():
        p = p / TRIALS_FILE
    if not p.is_file():
        raise FileNotFoundError(f"no evaluation trials at {str(p)!r} (an evaluation folder "
                                f"holds {TRIALS_FILE})")
    with p.open(newline="") as f:
        rows = list(csv.DictReader(f))
    missing = {"seed", "stages_passed", "steps"} - set(rows[0] if rows else {})
    if not rows or missing:
        raise ValueError(f"{str(p)!r} is not an evaluation's {TRIALS_FILE}: "
                         f"{'no rows' if not rows else f'no column(s) {sorted(missing)}'}")
    return {int(r["seed"]): r for r in rows}


def compare_evaluations(a: str | os.PathLike, b: str | os.PathLike) -> Comparison:
    """Evaluations ``a`` and ``b`` (folders or trials.csv files) paired on their shared seeds."""
    ta, tb = read_trials(a), read_trials(b)
    seeds = sorted(set(ta) & set(tb))
    if not seeds:
        raise ValueError(f"{str(a)!r} and {str(b)!r} share no trial seed: their trials "
                         "cannot be paired (evaluate both with the same algorithm.eval.seed)")
    stage_cols = [k for k in ta[seeds[0]] if k.startswith("stage") and k[5:].isdigit()]
    stages = []
    for s in range(1, len(stage_cols) + 1):
        pa = [int(ta[x]["stages_passed"]) >= s for x in seeds]
        pb = [int(tb[x]["stages_passed"]) >= s for x in seeds]
        both = sum(x and y for x, y in zip(pa, pb, strict=True))
        only_a = sum(x and not y for x, y in zip(pa, pb, strict=True))
        only_b = sum(y and not x for x, y in zip(pa, pb, strict=True))
        stages.append(StageComparison(s, both, only_a, only_b,
                                      len(seeds) - both - only_a - only_b,
                                      mcnemar_exact(only_a, only_b)))
    identical = sum(ta[x]["steps"] == tb[x]["steps"]
                    and ta[x]["stages_passed"] == tb[x]["stages_passed"] for x in seeds)
    return Comparison(seeds=len(seeds), identical=identical, stages=stages)


def format_comparison(c: Comparison, name_a: str = "A", name_b: str = "B") -> str:
    """A markdown table of :class:`Comparison`, one row per stage."""
    lines = [f"{c.seeds} shared trial seeds, {c.identical} trials identical (same stages "
             "passed, same steps)", "",
             f"| stage | {name_a} | {name_b} | both | only {name_a} | only {name_b} | neither "
             "| McNemar exact p |", "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {s.stage} | {s.a} | {s.b} | {s.both} | {s.only_a} | {s.only_b} | "
              f"{s.neither} | {s.p_value:.3g} |" for s in c.stages]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m avid_rl.learning.compare",
        description="Compare two evaluations on the same trial seeds, trial by trial.")
    parser.add_argument("a", help="evaluation folder (or its trials.csv)")
    parser.add_argument("b", help="another evaluation folder (or trials.csv)")
    args = parser.parse_args(argv)
    try:
        print(f"A: {args.a}\nB: {args.b}\n")
        print(format_comparison(compare_evaluations(args.a, args.b)))
    except (FileNotFoundError, ValueError) as e:
        parser.exit(2, f"{parser.prog}: error: {e}\n")


if __name__ == "__main__":
    main()
