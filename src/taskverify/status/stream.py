"""A status filter for a video stream: a two-state hidden Markov model over the success
probability of each frame.

:meth:`TaskStatusEstimator.assess` judges one frame per camera, with no memory. Over a
stream, a single frame's false claim (a blur, a hand passing) should not end a task, and a
single frame's doubt should not undo a finished one. :class:`SuccessFilter` keeps the
posterior probability that the task is done: between frames the state switches with
probability ``switch``, and each frame's calibrated probability ``p`` is taken as the
likelihood ratio ``p / (1 - p)`` (the estimator's calibration assumes even odds, so this is
its evidence). The filter claims success while the posterior is at least ``threshold``.
A frame judged nothing (``None``: no target seen) leaves the posterior to drift.

:func:`stream_metrics` measures a filter over recorded episodes: frame F1, the delay from the
first truly successful frame to the first success call, and the false success calls (runs of
claimed frames that start on a frame that is not done) per episode.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from taskverify.evaluation.metrics import f1_score

EPS = 1e-4  # a frame's probability is clipped to [EPS, 1 - EPS]: no frame is certain


class SuccessFilter:
    """Two-state forward filter over per-frame success probabilities.

    Parameters
    ----------
    switch : float
        Probability, per frame, that the task changes state (done <-> not done), in (0, 0.5].
    threshold : float
        Posterior at or above which the filter claims success.
    prior : float
        Posterior before the first frame.
    """

    def __init__(self, switch: float = 0.1, threshold: float = 0.5, prior: float = 0.1):
        if not 0.0 < switch <= 0.5:
            raise ValueError(f"switch must be in (0, 0.5], got {switch}")
        self.switch = float(switch)
        self.threshold = float(threshold)
        self.prior = float(prior)
        self.reset()

    def reset(self) -> None:
        """A new stream: the posterior returns to the prior."""
        self.posterior = self.prior

    def update(self, probability: float | None) -> bool:
        """Take one frame's success probability (None: not judged); True while success is
        claimed."""
        q = self.posterior * (1 - self.switch) + (1 - self.posterior) * self.switch
        if probability is not None:
            p = float(np.clip(probability, EPS, 1 - EPS))
            done, not_done = q * p, (1 - q) * (1 - p)
            q = done / (done + not_done)
        self.posterior = q
        return q >= self.threshold

    def run(self, probabilities: Iterable[float | None]) -> list[bool]:
        """The claims over one whole stream (reset first)."""
        self.reset()
        return [self.update(p) for p in probabilities]


def stream_metrics(
    episodes: Sequence[tuple[Sequence[float | None], Sequence[bool]]],
    claim=None,
) -> dict[str, float]:
    """Frame F1, success delay and false calls of a claim rule over episodes.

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
