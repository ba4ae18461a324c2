"""Metrics, the evaluation protocol (docs/design.md §7) and the report."""

from taskverify.dataset.metrics_file import update_metrics
from taskverify.evaluation.evaluator import StatusEvaluator
from taskverify.evaluation.metrics import (
    confusion,
    f1_score,
    mean_angular_error,
    mean_position_error,
)
from taskverify.evaluation.protocol import evaluate_workspace

__all__ = [
    "StatusEvaluator",
    "confusion",
    "evaluate_workspace",
    "f1_score",
    "mean_angular_error",
    "mean_position_error",
    "update_metrics",
]
