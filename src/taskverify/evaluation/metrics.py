"""Pure metric functions of the evaluation protocol (Tables I-III of the paper)."""

from __future__ import annotations

import numpy as np

from taskverify.geometry.angles import angular_distance


def f1_score(predicted, truth, zero_division: float = 0.0) -> float:
    """F1 of boolean predictions against boolean truth (the positive class is True).

    Equals ``sklearn.metrics.f1_score(truth, predicted, zero_division=...)``: with no true
    and no predicted positive it is ``zero_division``.
    """
    p = np.asarray(predicted, bool).ravel()
    t = np.asarray(truth, bool).ravel()
    if p.shape != t.shape:
        raise ValueError(f"predicted {p.shape} and truth {t.shape} differ in length")
    tp = int(np.sum(p & t))
    denom = int(np.sum(p)) + int(np.sum(t))
    return float(zero_division) if denom == 0 else 2.0 * tp / denom


def confusion(predicted, truth) -> dict[str, int]:
    """Counts ``tp, fp, fn, tn`` of boolean predictions."""
    p = np.asarray(predicted, bool).ravel()
    t = np.asarray(truth, bool).ravel()
    return {
        "tp": int(np.sum(p & t)),
        "fp": int(np.sum(p & ~t)),
        "fn": int(np.sum(~p & t)),
        "tn": int(np.sum(~p & ~t)),
    }


def mean_position_error(predicted, truth) -> float:
    """Mean Euclidean distance between (N, 2) point sets, pixels; NaN for N = 0."""
    p = np.asarray(predicted, float).reshape(-1, 2)
    t = np.asarray(truth, float).reshape(-1, 2)
    if len(p) != len(t):
        raise ValueError(f"{len(p)} predictions but {len(t)} truths")
    return float(np.mean(np.linalg.norm(p - t, axis=1))) if len(p) else float("nan")


def mean_angular_error(predicted, truth, order: int = 1) -> float:
    """Mean symmetry-aware angular distance, radians; NaN for no angles."""
    p = np.asarray(predicted, float).ravel()
    t = np.asarray(truth, float).ravel()
    if len(p) != len(t):
        raise ValueError(f"{len(p)} predictions but {len(t)} truths")
    return float(np.mean(angular_distance(p, t, order))) if len(p) else float("nan")
