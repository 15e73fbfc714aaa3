"""Training loops for the built-in models (supervised fine-tuning first)."""

from hiroc.train.executor_sft import ExecutorSftConfig, train_executor
from hiroc.train.planner_eval import cross_validate_planner
from hiroc.train.planner_sft import PlannerSftConfig, evaluate_planner, train_planner

__all__ = [
    "ExecutorSftConfig",
    "PlannerSftConfig",
    "cross_validate_planner",
    "evaluate_planner",
    "train_executor",
    "train_planner",
]
