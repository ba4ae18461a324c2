"""taskverify: visual task outcome verification and guidance for robot manipulation.

The Python API, importable from here::

    from taskverify import TaskStatusEstimator, read_image

    est = TaskStatusEstimator.load("runs/demo/models")
    status = est.assess({"base": read_image("base.png"), "side": read_image("side.png")})
    print(status.status, status.confidence)

The names below are loaded on first use (PEP 562): ``import taskverify`` imports no
numerical library until one of them is asked for, and none of them imports PyTorch before
a model is loaded.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# public name -> the module that defines it
_EXPORTS = {
    "TaskStatusEstimator": "taskverify.status.estimator",
    "TaskStatus": "taskverify.types",
    "Status": "taskverify.types",
    "Pose2D": "taskverify.types",
    "Pose3D": "taskverify.types",
    "Detection": "taskverify.types",
    "ProMP": "taskverify.motion",
    "TaskSpec": "taskverify.tasks",
    "load_task": "taskverify.tasks",
    "Config": "taskverify.config",
    "InputError": "taskverify.errors",
    "read_image": "taskverify.dataset",
}

__all__ = [  # a literal list, for linters; tests/test_api.py checks it against _EXPORTS
    "Config",
    "Detection",
    "InputError",
    "Pose2D",
    "Pose3D",
    "ProMP",
    "Status",
    "TaskSpec",
    "TaskStatus",
    "TaskStatusEstimator",
    "__version__",
    "load_task",
    "read_image",
]

if TYPE_CHECKING:  # for type checkers and IDEs; at run time __getattr__ loads them
    from taskverify.config import Config
    from taskverify.dataset import read_image
    from taskverify.errors import InputError
    from taskverify.motion import ProMP
    from taskverify.status.estimator import TaskStatusEstimator
    from taskverify.tasks import TaskSpec, load_task
    from taskverify.types import Detection, Pose2D, Pose3D, Status, TaskStatus


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'taskverify' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
