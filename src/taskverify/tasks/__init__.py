"""Task specs (built-in TOML files beside this module), their loader and success predicate."""

from taskverify.tasks.builtin import BUILTIN_TASKS, builtin_task_names, resolve_task_path
from taskverify.tasks.loading import load_task, parse_task
from taskverify.tasks.spec import (
    CameraSpec,
    Instance,
    Part,
    TaskSpec,
    Tolerance,
    category_names,
    require_simulator,
    simulator_gaps,
)
from taskverify.tasks.success import GoalError, goal_error, is_success, relative_pose

__all__ = [
    "BUILTIN_TASKS",
    "CameraSpec",
    "GoalError",
    "Instance",
    "Part",
    "TaskSpec",
    "Tolerance",
    "builtin_task_names",
    "category_names",
    "goal_error",
    "is_success",
    "load_task",
    "parse_task",
    "relative_pose",
    "require_simulator",
    "resolve_task_path",
    "simulator_gaps",
]
