"""The paper's comparison methods (§V-A, Tables I and II), one ``method=`` each.

``bc`` (behavioural cloning from robot demos), ``bco`` (BCO from robot demo
observations), ``full_video`` (BCO on translated human demos), ``pixel_space``
(visual-foresight planning with pixel classifiers, stage-wise), ``tcn`` (single-view TCN
reward with AVID's world model and latent CEM). ``avid`` itself is the main job's own
pipeline (:func:`avid_rl.jobs.run_avid`).

Each is a :class:`~avid_rl.methods.common.MethodRunner` named by the ``_target_`` of
``conf/method/<name>.yaml``; :func:`~avid_rl.methods.run.run_method` runs one end to end.
"""

from avid_rl.learning.evaluate import wilson_interval
from avid_rl.methods.common import MethodRunner, evaluate
from avid_rl.methods.run import (
    attach_shared_rl,
    build_runner,
    load_datasets,
    resolve_translator,
    run_method,
)
from avid_rl.runs.results import (
    RESULTS_FILE,
    TRIALS_FILE,
    DataBudget,
    build_results,
    write_results,
)

__all__ = [
    "RESULTS_FILE", "TRIALS_FILE", "DataBudget", "MethodRunner", "attach_shared_rl",
    "build_results", "build_runner", "evaluate", "load_datasets", "resolve_translator",
    "run_method", "wilson_interval", "write_results",
]
