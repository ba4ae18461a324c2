"""Closed-loop guidance: the ProMP-planned, estimator-observed loop and its safety limits.

* :class:`GuidanceController` (``guidance``): the paper's loop (II-B, III-C), talking only
  to a :class:`~taskverify.world.protocols.Robot` and an estimator's ``assess``;
* :class:`SafeRobot`, :class:`SafetyLimits` (``safety``): workspace, step-length and
  joint-limit checks before every command;
* :func:`run_guidance` (``trials``): robot trials in the simulator, closed loop beside the
  open-loop baseline under the same calibration error;
* :class:`OracleEstimator` (``oracle``): a ground-truth stand-in for the estimator.

Importing this package does not import the simulator.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from taskverify.control.guidance import (
    GuidanceController,
    GuidanceResult,
    StepRecord,
    clip_step,
    fuse_goal,
)
from taskverify.control.safety import SafeRobot, SafetyLimits, check_command

if TYPE_CHECKING:
    from taskverify.control.oracle import OracleEstimator, truth_promp
    from taskverify.control.trials import run_guidance

__all__ = [
    "GuidanceController",
    "GuidanceResult",
    "OracleEstimator",
    "SafeRobot",
    "SafetyLimits",
    "StepRecord",
    "check_command",
    "clip_step",
    "fuse_goal",
    "run_guidance",
    "truth_promp",
]


def __getattr__(name: str) -> Any:
    if name in ("OracleEstimator", "truth_promp"):
        from taskverify.control import oracle

        return getattr(oracle, name)
    if name == "run_guidance":
        from taskverify.control import trials

        return trials.run_guidance
    raise AttributeError(f"module 'taskverify.control' has no attribute {name!r}")
