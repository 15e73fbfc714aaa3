"""Training loops for the built-in models (supervised fine-tuning first)."""

from hiroc.train.planner_sft import PlannerSftConfig, evaluate_planner, train_planner

__all__ = ["PlannerSftConfig", "evaluate_planner", "train_planner"]
