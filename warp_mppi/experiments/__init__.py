"""Closed-loop experiments: scenarios, the runner (single and batched), metrics, results, tuning and the scripts'
shared harness."""

from .batch import Case, plan_batches, run_batch, run_cases
from .metrics import compute_metrics, summary_line
from .results import Result
from .runner import CONTROLLERS, make_controller, prepare_case, run, run_case
from .scenario import SCENARIOS, TASK_WEIGHTS, Scenario, get_scenario, load_scenario
from .tuning import TuneError, TuneResult, tune

__all__ = [
    "CONTROLLERS", "SCENARIOS", "TASK_WEIGHTS", "Case", "Result", "Scenario", "compute_metrics", "get_scenario",
    "load_scenario", "make_controller", "plan_batches", "prepare_case", "run", "run_batch", "run_case", "run_cases",
    "summary_line", "tune", "TuneError", "TuneResult",
]  # fmt: skip
