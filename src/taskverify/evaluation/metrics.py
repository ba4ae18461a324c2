"""Pure metric functions of the evaluation protocol (Tables I-III of the paper)."""

from __future__ import annotations

from collections.abc import Sequence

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


def roc_auc(scores, truth) -> float:
    """Area under the ROC curve of ``scores`` for boolean ``truth``; NaN with one class.

    The Mann-Whitney statistic with ties counted half (average ranks), which equals
    ``sklearn.metrics.roc_auc_score``.
    """
    from scipy.stats import rankdata

    s = np.asarray(scores, float).ravel()
    t = np.asarray(truth, bool).ravel()
    if s.shape != t.shape:
        raise ValueError(f"scores {s.shape} and truth {t.shape} differ in length")
    n_pos, n_neg = int(t.sum()), int((~t).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    r = rankdata(s)
    return float((r[t].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def calibration_error(probabilities, truth, bins: int = 10) -> float:
    """Expected calibration error: the frame-weighted mean, over ``bins`` equal-width
    bins of the probability, of |mean probability - fraction true|; NaN for no frames."""
    p = np.asarray(probabilities, float).ravel()
    t = np.asarray(truth, bool).ravel()
    if p.shape != t.shape:
        raise ValueError(f"probabilities {p.shape} and truth {t.shape} differ in length")
    if p.size == 0:
        return float("nan")
    idx = np.minimum((np.clip(p, 0.0, 1.0) * bins).astype(int), bins - 1)
    err = 0.0
    for b in range(bins):
        m = idx == b
        if m.any():
            err += m.sum() * abs(float(p[m].mean()) - float(t[m].mean()))
    return float(err / p.size)


def stream_metrics(
    episodes: Sequence[tuple[Sequence[float | None], Sequence[bool]]],
    claim=None,
) -> dict[str, float]:
    """Frame F1, success delay and false calls of a claim rule over episodes (a stream
    filter such as :class:`taskverify.status.stream.SuccessFilter`).

    Parameters
    ----------
    episodes : sequence of (probabilities, truth)
        Per episode, each frame's success probability (None: not judged) and whether it
        is truly done, in frame order.
    claim : callable (probabilities -> list of bool), optional
        The rule; default: each frame alone at 0.5.

    Returns
    -------
    dict
        ``f1`` over all frames; ``delay_frames``: the mean, over the episodes that become
        done and are claimed at or after that, of the frames from the first done frame to
        the first claim there (``None`` without such an episode); ``missed_fraction``: of
        the episodes that become done, those never claimed from then on;
        ``false_calls_per_episode``: runs of claims that start on a frame not done.
    """
    claim = claim or (lambda ps: [p is not None and p >= 0.5 for p in ps])
    preds, truths, delays = [], [], []
    false_calls, done_eps, missed = 0, 0, 0
    for probs, truth in episodes:
        c = list(claim(list(probs)))
        t = [bool(x) for x in truth]
        preds += c
        truths += t
        prev = False
        for ci, ti in zip(c, t, strict=True):
            if ci and not prev and not ti:
                false_calls += 1
            prev = ci
        if any(t):
            done_eps += 1
            first = t.index(True)
            later = [i for i in range(first, len(c)) if c[i]]
            if later:
                delays.append(later[0] - first)
            else:
                missed += 1
    return {
        "f1": f1_score(preds, truths),
        "delay_frames": float(np.mean(delays)) if delays else None,
        "missed_fraction": missed / done_eps if done_eps else None,
        "false_calls_per_episode": false_calls / max(1, len(episodes)),
    }
