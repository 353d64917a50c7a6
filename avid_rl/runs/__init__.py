"""What every run builds on: its components, its cached phases, its results.

:mod:`avid_rl.runs.components` (adapters to the stage machine's protocols and factories
from config), :mod:`avid_rl.runs.phases` (the phase cache and AVID's cached phases) and
:mod:`avid_rl.runs.results` (the one writer of ``results.json`` + ``trials.csv``, whose
names this package re-exports). The jobs that run them are in :mod:`avid_rl.jobs`.
"""

from avid_rl.runs.results import (
    ASSUMPTION_KEYS,
    RESULTS_FILE,
    TRIALS_FILE,
    DataBudget,
    build_results,
    check_assumptions,
    write_results,
)

__all__ = ["ASSUMPTION_KEYS", "RESULTS_FILE", "TRIALS_FILE", "DataBudget",
           "build_results", "check_assumptions", "write_results"]
