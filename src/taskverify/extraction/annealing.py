"""Refinement of poses: annealed importance resampling of particles from the coarse to
the fine kernel, ending in a mean-shift step, with the priors that shape the objective
(the deformation prior, the tracker's motion prior) and the covariance of the annealed
posterior ``p(pose) ~ exp(beta * score)``.

NumPy has no systematic (low-variance) resampler, hence :func:`systematic_resample`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from taskverify.extraction.features import ImageFeatures
from taskverify.extraction.model import AppearanceModel
from taskverify.extraction.scoring import score_poses
from taskverify.geometry.angles import wrap_angle

if TYPE_CHECKING:
    from taskverify.extraction.pose import SearchParams


def systematic_resample(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` draws from ``weights`` (any non-negative, not all zero), low variance.

    NumPy has no systematic (low-variance) resampler; ``rng.choice`` is multinomial, which
    loses particles needlessly at every step.
    """
    w = np.asarray(weights, float)
    c = np.cumsum(w / w.sum())
    c[-1] = 1.0
    u = (rng.random() + np.arange(n)) / n
    return np.searchsorted(c, u, side="left")


def perturb(poses: np.ndarray, sigma, rng: np.random.Generator) -> np.ndarray:
    """Gaussian moves of poses (P, 6).

    ``sigma`` = ``(x and y px, alpha rad, log scale[, u, v])``; without the last two the
    deformation is left as it is.
    """
    out = poses.copy()
    n = len(poses)
    out[:, 0:2] += rng.normal(0.0, sigma[0], (n, 2))
    out[:, 2] += rng.normal(0.0, sigma[1], n)
    out[:, 3] *= np.exp(rng.normal(0.0, sigma[2], n))
    if len(sigma) > 3:
        out[:, 4] += rng.normal(0.0, sigma[3], n)
        out[:, 5] += rng.normal(0.0, sigma[4], n)
    return out


@dataclass(frozen=True)
class MotionPrior:
    """A Gaussian prior on the pose (the tracker's prediction), as a score penalty.

    The objective maximised is ``score - weight * d2`` with ``d2`` the squared Mahalanobis
    distance of ``(x, y, alpha, log scale, u, v)`` from ``mean`` under the per-axis
    standard deviations ``sigma = (xy px, alpha rad, log scale, u, v)``: the log-posterior
    of a Gaussian
    motion model, with ``weight`` the ratio of the likelihood's temperature to the
    prior's. It keeps the estimate where the motion model puts it along directions the
    image does not fix (a part mostly hidden), and costs nothing where it does.
    """

    mean: np.ndarray
    sigma: tuple[float, ...]
    weight: float

    def penalty(self, poses: np.ndarray) -> np.ndarray:
        m, (sxy, sa, ss, su, sv) = self.mean, self.sigma
        d2 = ((poses[:, 0] - m[0]) ** 2 + (poses[:, 1] - m[1]) ** 2) / sxy**2
        d2 = d2 + (wrap_angle(poses[:, 2] - m[2]) / sa) ** 2
        d2 = d2 + (np.log(poses[:, 3] / m[3]) / ss) ** 2
        d2 = d2 + ((poses[:, 4] - m[4]) / su) ** 2 + ((poses[:, 5] - m[5]) / sv) ** 2
        return self.weight * d2


def shape_penalty(poses: np.ndarray, params: SearchParams) -> np.ndarray:
    """The deformation prior's cost per pose (P,), in score units."""
    return params.shape_weight * (poses[:, 4] ** 2 + poses[:, 5] ** 2) / params.shape_sigma**2


def _objective(model, feats, poses, fine, prior, params):
    s = score_poses(model, feats, poses, fine=fine)
    o = s - shape_penalty(poses, params)
    return (o if prior is None else o - prior.penalty(poses)), s


def anneal(
    model: AppearanceModel,
    feats: ImageFeatures,
    particles: np.ndarray,
    params: SearchParams,
    rng: np.random.Generator,
    stages: int | None = None,
    first_scored: np.ndarray | None = None,
    start: int = 0,
    prior: MotionPrior | None = None,
    deform: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Annealed importance resampling from the particles, coarse kernel first.

    Each stage resamples by ``exp(beta * objective)``, perturbs with that stage's sigma
    and re-scores; the best particle ever seen is kept (elitism). The result is the best
    particle, improved by a mean-shift step (the posterior-weighted mean of the last
    stage's particles) when that does better. The objective is the score, minus the
    ``prior``'s penalty when one is given.

    Parameters
    ----------
    particles : array (P, 6)
        Starting poses.
    stages : int, optional
        Use only the first ``stages`` stages of the schedule.
    first_scored : array (P,), optional
        Objective values of ``particles`` if already computed (with the coarse kernel
        when ``start`` is 0).
    start : int
        Begin at this stage of the schedule (a polish of a pose already close).
    prior : MotionPrior, optional
    deform : bool
        Refine the deformation ``(u, v)`` too (else it is kept as it is).

    Returns
    -------
    best : array (6,)
    particles : array (P, 6), the last stage's particles
    scores : array (P,), their objective values (fine kernel)
    best_score : float
        The best pose's score (without the prior's penalty).
    """
    end = stages or len(params.anneal_sigma)
    sig = params.anneal_sigma[start:end]
    betas = params.anneal_beta[start:end]
    n = len(particles)
    P = np.asarray(particles, float).copy()
    S = first_scored
    if S is None:
        S, _ = _objective(model, feats, P, start > 0, prior, params)
    best, best_o, best_s = P[int(np.argmax(S))].copy(), -np.inf, 0.0
    have_fine = False
    if start > 0:
        i = int(np.argmax(S))
        best_o, best_s = float(S[i]), float(score_poses(model, feats, P[i : i + 1])[0])
        have_fine = True
    for st, (sg, beta) in enumerate(zip(sig, betas, strict=True), start=start):
        idx = systematic_resample(np.exp(beta * (S - S.max())), n, rng)
        P = perturb(P[idx], sg if deform else sg[:3], rng)
        fine = st > 0
        if have_fine:
            P[0] = best
        S, raw = _objective(model, feats, P, fine, prior, params)
        if fine:
            i = int(np.argmax(S))
            if S[i] > best_o:
                best, best_o, best_s = P[i].copy(), float(S[i]), float(raw[i])
            have_fine = True
    if not have_fine:  # a coarse-only schedule: rescore with the fine kernel
        S, raw = _objective(model, feats, P, True, prior, params)
        i = int(np.argmax(S))
        best, best_o, best_s = P[i].copy(), float(S[i]), float(raw[i])
    w = np.exp(params.posterior_beta * (S - S.max()))
    mean = _weighted_mean(P, w)
    mo, ms = _objective(model, feats, mean[None], True, prior, params)
    if mo[0] > best_o:
        best, best_s = mean, float(ms[0])
    return best, P, S, best_s


def _weighted_mean(poses: np.ndarray, w: np.ndarray) -> np.ndarray:
    w = w / w.sum()
    a0 = poses[int(np.argmax(w)), 2]
    da = wrap_angle(poses[:, 2] - a0)
    return np.array(
        [
            np.sum(w * poses[:, 0]),
            np.sum(w * poses[:, 1]),
            a0 + np.sum(w * da),
            math.exp(np.sum(w * np.log(poses[:, 3]))),
            np.sum(w * poses[:, 4]),
            np.sum(w * poses[:, 5]),
        ]
    )


def posterior_covariance(
    poses: np.ndarray, scores: np.ndarray, center: np.ndarray, beta: float
) -> np.ndarray:
    """Covariance (6, 6) of ``(x, y, alpha, log scale, u, v)`` under ``exp(beta score)``.

    Angles are taken relative to ``center``'s (wrapped), so the covariance is meaningful
    across the +-pi seam.
    """
    w = np.exp(beta * (scores - scores.max()))
    w = w / w.sum()
    d = np.stack(
        [
            poses[:, 0] - center[0],
            poses[:, 1] - center[1],
            wrap_angle(poses[:, 2] - center[2]),
            np.log(poses[:, 3] / center[3]),
            poses[:, 4] - center[4],
            poses[:, 5] - center[5],
        ],
        axis=1,
    )
    mu = w @ d
    dd = d - mu
    return (dd * w[:, None]).T @ dd + np.diag([1e-4, 1e-4, 1e-8, 1e-8, 1e-8, 1e-8])
