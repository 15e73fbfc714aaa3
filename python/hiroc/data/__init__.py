"""Datasets: expert demos in LIBERO's HDF5 layout with subgoal labels (`hiroc data generate`)."""

from hiroc.data.demos import (
    DatasetError,
    Demo,
    GenerateReport,
    TaskDemos,
    generate,
    load_task_demos,
    record_demo,
    task_path,
    write_action_stats,
    write_task_demos,
)

__all__ = [
    "DatasetError",
    "Demo",
    "GenerateReport",
    "TaskDemos",
    "generate",
    "load_task_demos",
    "record_demo",
    "task_path",
    "write_action_stats",
    "write_task_demos",
]
