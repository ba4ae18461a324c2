"""What a ProMP says about observations: the Gaussian conditioning of its weights on
observed trajectory points (via-points), and how well a point fits the distribution at a
phase (its likelihood, and the phase where it fits best).

An observation is the true trajectory point corrupted by Gaussian noise,
``y_obs = y(z) + e``, ``e ~ N(0, R)``, ``R`` in squared trajectory units
(:data:`OBSERVATION_VARIANCE` by default). The functions work on the weight distribution
and basis activations of :class:`~taskverify.motion.promp.ProMP` (weight layout in
:mod:`taskverify.motion.promp`), already checked by it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg.lapack import dpotrf, dtrtrs
from scipy.optimize import minimize_scalar

from taskverify.errors import InputError

OBSERVATION_VARIANCE = 1e-4
"""Default observation noise variance (squared trajectory units), as in the paper."""


def condition_weights(
    mu: np.ndarray,
    sigma: np.ndarray,
    phi: np.ndarray,
    observed: np.ndarray | None,
    y: np.ndarray,
    noise: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The exact Gaussian posterior of the weights given ``m * d`` observed scalars
    ``y = H w + e``, ``e ~ N(0, R)``::

        G = Sigma_w H^T                       (n_weights, m d), computed once
        C = H G + R = L L^T                   Cholesky; no explicit inverse
        mu_w'    = mu_w + G C^-1 (y - H mu_w)
        Sigma_w' = Sigma_w - V^T V,  V = L^-1 G^T, then symmetrised

    This costs ``O(n_weights^2 m d)``, never ``O(n_weights^3)``.

    Parameters
    ----------
    mu : array (n_weights,)
        Weight mean ``mu_w``, blocks of ``B`` per dimension.
    sigma : array (n_weights, n_weights)
        Weight covariance ``Sigma_w``.
    phi : array (m, B)
        Basis activations at the observations' phases.
    observed : int array (d,) or None
        Indices of the observed dimensions; None for all of them.
    y : array (m, d), trajectory units
        Observed values.
    noise : array (m, d, d), squared trajectory units
        Observation noise covariance ``R`` of each observation.

    Returns
    -------
    mean : array (n_weights,)
    cov : array (n_weights, n_weights)
        Symmetric.
    """
    m, b = phi.shape
    n_w = mu.size
    big_d = n_w // b
    d = y.shape[1]
    if observed is None:
        observed = slice(None)  # a view instead of a gather: the common case
    # G = Sigma_w H^T, column (j, e) for phase j and observed dimension e: (n_w, m d).
    gain = (sigma.reshape(n_w * big_d, b) @ phi.T).reshape(n_w, big_d, m)
    gain = gain[:, observed, :].transpose(0, 2, 1).reshape(n_w, m * d)
    # H G: the rows of G in the observed blocks, weighted by phi of each phase: (m d, m d).
    rows = gain.reshape(big_d, b, m * d)[observed]  # (d, B, m d)
    innovation_cov = (phi @ rows).transpose(1, 0, 2).reshape(m * d, m * d)
    innovation_cov = innovation_cov + _block_diag(noise)
    chol, info = dpotrf(innovation_cov, lower=1, clean=1)  # reads the lower triangle only
    if info != 0:
        raise InputError(
            None,
            "the predicted observation covariance is singular; use a positive "
            "observation variance or cov_reg > 0",
            "cov",
        )
    predicted = (phi @ mu.reshape(big_d, b).T)[:, observed]  # (m, d)
    # One forward substitution L^-1 [G^T | y - H mu] (a solve, never an inverse).
    rhs = np.concatenate([gain.T, (y - predicted).reshape(m * d, 1)], axis=1)
    solved = _forward_substitution(chol, rhs)
    v, whitened = solved[:, :-1], solved[:, -1]  # (m d, n_w), (m d,)
    new_mean = mu + v.T @ whitened
    new_cov = sigma - v.T @ v
    new_cov = 0.5 * (new_cov + new_cov.T)
    return new_mean, new_cov


def log_density(
    mean: np.ndarray, cov: np.ndarray, point: np.ndarray, noise: np.ndarray
) -> np.ndarray:
    """``log N(point; mean, cov + noise)`` at each of ``n`` phases.

    Parameters
    ----------
    mean : array (n, D), trajectory units
        The distribution's mean at each phase.
    cov : array (n, D, D), squared trajectory units
        Its covariance at each phase.
    point : array (n, D)
        The observed point at each phase.
    noise : array (D, D)
        Observation noise covariance ``R``.

    Returns
    -------
    log_density : array (n,)
    """
    chol = _stacked_cholesky(cov + noise)
    residual = point - mean
    white = np.linalg.solve(chol, residual[..., None])[..., 0]
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    n_dims = mean.shape[1]
    return -0.5 * ((white**2).sum(axis=1) + log_det + n_dims * np.log(2.0 * np.pi))


def estimate_phase(
    mean: Callable[[np.ndarray], np.ndarray],
    cov: Callable[[np.ndarray], np.ndarray],
    point: np.ndarray,
    grid: np.ndarray,
    noise: np.ndarray,
    criterion: str,
) -> float:
    """The phase at which ``point`` fits the distribution best.

    A search over ``grid`` followed by a bounded scalar refinement (Brent) between the
    grid neighbours of the best grid phase; the refinement is kept only if it scores better.
    :meth:`~taskverify.motion.promp.ProMP.estimate_phase` explains the criteria.

    Parameters
    ----------
    mean, cov : callable
        The distribution's mean (n, D) and covariance (n, D, D) at phases (n,).
    point : array (D,), trajectory units
        The observed point.
    grid : array (n_grid,)
        Sorted, distinct phases in ``[0, 1]``.
    noise : array (D, D), squared trajectory units
        Observation noise covariance ``R``.
    criterion : {"mahalanobis", "likelihood"}

    Returns
    -------
    phase : float in [0, 1]
    """

    def score(z: np.ndarray) -> np.ndarray:
        total = cov(z) + noise
        chol = _stacked_cholesky(total)
        white = np.linalg.solve(chol, (point - mean(z))[..., None])[..., 0]
        value = 0.5 * (white**2).sum(axis=1)
        if criterion == "likelihood":
            value = value + np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        return value  # to be minimised

    zs = grid
    values = score(zs)
    best = int(np.argmin(values))
    lower, upper = zs[max(best - 1, 0)], zs[min(best + 1, zs.size - 1)]
    if upper <= lower:
        return float(zs[best])
    result = minimize_scalar(
        lambda z: float(score(np.array([z]))[0]),
        bounds=(float(lower), float(upper)),
        method="bounded",
        options={"xatol": 1e-7},
    )
    if result.success and result.fun <= values[best]:
        return float(np.clip(result.x, 0.0, 1.0))
    return float(zs[best])


def _stacked_cholesky(covariances: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of ``(n, D, D)`` covariances, with a usable error if singular."""
    try:
        return np.linalg.cholesky(covariances)
    except np.linalg.LinAlgError:
        raise InputError(
            None,
            "the trajectory covariance plus observation noise is singular at some phase; "
            "use a positive observation variance",
            "cov",
        ) from None


def _forward_substitution(lower: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``lower^-1 rhs`` for a lower-triangular, non-singular ``lower`` (LAPACK ``trtrs``)."""
    solution, info = dtrtrs(lower, rhs, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"triangular solve failed (LAPACK info {info})")
    return solution


def _block_diag(blocks: np.ndarray) -> np.ndarray:
    """Block-diagonal matrix from ``(m, d, d)`` blocks."""
    m, d, _ = blocks.shape
    if m == 1:
        return blocks[0]
    out = np.zeros((m * d, m * d))
    for j in range(m):
        out[j * d : (j + 1) * d, j * d : (j + 1) * d] = blocks[j]
    return out
