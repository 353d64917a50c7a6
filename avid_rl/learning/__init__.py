"""Feedback oracles, Algorithm 1 (the stage-wise trainer), evaluation and the report."""

from avid_rl.learning.evaluate import (
    EvalResult,
    TrialResult,
    evaluate,
    evaluate_checkpoint,
    format_table,
    plot_feedback,
    run_trial,
    wilson_interval,
)
from avid_rl.learning.oracles import (
    FeedbackOracle,
    KeyboardOracle,
    NoisyOracle,
    ScriptedOracle,
    SimOracle,
    read_query_log,
    stage_reached,
)
from avid_rl.learning.report import write_report
from avid_rl.learning.stagewise import (
    AlgorithmConfig,
    Classifiers,
    Env,
    Model,
    Planner,
    StageWiseTrainer,
    algorithm_config,
    load_checkpoint,
)

__all__ = [
    "AlgorithmConfig", "Classifiers", "Env", "EvalResult", "FeedbackOracle", "KeyboardOracle",
    "Model", "NoisyOracle", "Planner", "ScriptedOracle", "SimOracle", "StageWiseTrainer",
    "TrialResult", "algorithm_config", "evaluate", "evaluate_checkpoint", "format_table",
    "load_checkpoint", "plot_feedback", "read_query_log", "run_trial", "stage_reached",
    "wilson_interval", "write_report",
]
