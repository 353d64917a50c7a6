"""Diagnostic ladder: privileged stand-ins for AVID's learned parts, to localise failures.

Rung 1 (:mod:`avid_rl.diagnostics.sim_cem`) plans in the true simulator with a shaped
reward and thresholds the tasks' own stage predicates.
"""

from avid_rl.diagnostics.sim_cem import (
    HOME_Z,
    RESET_IGNORES,
    SimCEM,
    at_reset,
    predicate_prob,
    quantity_predicates,
    shaped_reward,
    sim_quantities,
)

__all__ = ["HOME_Z", "RESET_IGNORES", "SimCEM", "at_reset", "predicate_prob",
           "quantity_predicates", "shaped_reward", "sim_quantities"]
