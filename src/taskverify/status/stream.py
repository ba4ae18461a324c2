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

:func:`taskverify.evaluation.metrics.stream_metrics` measures a filter over recorded
episodes.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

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
