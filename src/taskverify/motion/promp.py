"""Probabilistic movement primitives (ProMP) in pure NumPy.

A ProMP is a Gaussian distribution over trajectories ``y(z)`` of ``D`` dimensions indexed by a
phase ``z`` in ``[0, 1]`` (Paraschos et al., NIPS 2013). Each dimension is a weighted sum of
``B`` normalised radial basis functions, ``y_d(z) = phi(z) . w_d``, and the stacked weight
vector is Gaussian, ``w ~ N(mu_w, Sigma_w)``, so the trajectory is Gaussian at every phase and
jointly across phases and dimensions.

Weight layout
-------------
The weight vector has ``n_weights = D * B`` entries, one block of ``B`` per dimension:
``w = [w_0[0..B-1], w_1[0..B-1], ..., w_{D-1}[0..B-1]]``. The observation matrix at phase ``z``
is therefore ``Psi(z) = kron(I_D, phi(z))``, shape ``(D, D * B)``. ``Sigma_w`` is a full
``(D * B, D * B)`` matrix, so dimensions are coupled: observing one dimension moves the others
through the learned cross-covariance.

Phase and time
--------------
The phase is time divided by the duration of the motion, ``z = t / duration``
(:func:`time_to_phase`). Positions do not depend on the duration; velocities do, by the factor
``1 / duration`` (:meth:`ProMP.mean_velocity`).

Observation noise
-----------------
Conditioning treats an observation as the true trajectory point corrupted by Gaussian noise:
``y_obs = y(z) + e``, ``e ~ N(0, R)``. ``R`` is the observation noise covariance in squared
trajectory units (m^2 for positions in metres). The paper assumes variance ``1e-4``
(:data:`OBSERVATION_VARIANCE`, a standard deviation of 1 cm).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.linalg.lapack import dpotrf, dtrtrs
from scipy.optimize import minimize_scalar

from taskverify.errors import InputError

__all__ = [
    "DEFAULT_OVERLAP",
    "OBSERVATION_VARIANCE",
    "ProMP",
    "rbf_basis",
    "rbf_basis_derivative",
    "time_to_phase",
]

OBSERVATION_VARIANCE = 1e-4
"""Default observation noise variance (squared trajectory units), as in the paper."""

DEFAULT_OVERLAP = 0.7
"""Value at which neighbouring basis functions cross, relative to their peak (default width)."""

_PHASE_TOLERANCE = 1e-9  # phases this far outside [0, 1] are clipped (round-off of k + dk)
_FORMAT = "taskverify.ProMP"
_FORMAT_VERSION = 1


# --------------------------------------------------------------------------------------
# Pure functions: basis, phase
# --------------------------------------------------------------------------------------


def time_to_phase(times: ArrayLike, duration: float) -> np.ndarray:
    """Phase of each time of a motion that lasts ``duration`` seconds.

    Parameters
    ----------
    times : array-like, shape (n,), seconds
        Times since the start of the motion. Not modified.
    duration : float, seconds
        Duration of the whole motion; must be positive.

    Returns
    -------
    phases : ndarray, shape (n,)
        ``times / duration``, a new array.
    """
    duration = _positive_float(duration, "duration")
    return _as_float_array(times, "times") / duration


def rbf_basis(phases: ArrayLike, centers: ArrayLike, width: float) -> np.ndarray:
    """Normalised Gaussian radial basis functions.

    ``phi_j(z) = b_j(z) / sum_k b_k(z)`` with ``b_j(z) = exp(-(z - c_j)^2 / (2 width^2))``.
    The normalisation is computed for each phase on its own (after subtracting the largest
    exponent, so far-away phases do not underflow to 0/0), so a single phase gives exactly the
    row of a grid that contains it.

    Parameters
    ----------
    phases : array-like, shape (n,)
        Phases ``z``.
    centers : array-like, shape (B,)
        Centres ``c_j`` of the basis functions, in phase units.
    width : float
        Standard deviation of each Gaussian, in phase units.

    Returns
    -------
    phi : ndarray, shape (n, B)
        Activations; every row sums to one.
    """
    z = np.asarray(phases, dtype=float).reshape(-1, 1)
    c = np.asarray(centers, dtype=float).reshape(1, -1)
    scaled = (z - c) / width
    exponent = -0.5 * scaled * scaled
    exponent -= exponent.max(axis=1, keepdims=True)
    b = np.exp(exponent, out=exponent)
    b /= b.sum(axis=1, keepdims=True)
    return b


def rbf_basis_derivative(phases: ArrayLike, centers: ArrayLike, width: float) -> np.ndarray:
    """Derivative of :func:`rbf_basis` with respect to the phase.

    ``dphi_j/dz = phi_j(z) * (g_j(z) - sum_k phi_k(z) g_k(z))`` with
    ``g_j(z) = -(z - c_j) / width^2``.

    Parameters
    ----------
    phases : array-like, shape (n,)
        Phases ``z``.
    centers : array-like, shape (B,)
        Centres of the basis functions, in phase units.
    width : float
        Standard deviation of each Gaussian, in phase units.

    Returns
    -------
    dphi : ndarray, shape (n, B), per unit phase
        Derivatives; every row sums to zero.
    """
    z = np.asarray(phases, dtype=float).reshape(-1, 1)
    c = np.asarray(centers, dtype=float).reshape(1, -1)
    phi = rbf_basis(phases, centers, width)
    g = -(z - c) / width**2
    return phi * (g - (phi * g).sum(axis=1, keepdims=True))


def default_width(n_basis: int, overlap: float = DEFAULT_OVERLAP) -> float:
    """Width at which neighbours on ``linspace(0, 1, n_basis)`` cross at ``overlap`` of the peak.

    Two Gaussians of standard deviation ``s`` whose centres are ``delta`` apart take the value
    ``exp(-delta^2 / (8 s^2))`` halfway between them; solving for ``s`` gives
    ``s = delta / sqrt(-8 ln(overlap))``.

    Parameters
    ----------
    n_basis : int
        Number of basis functions, at least 2.
    overlap : float
        Crossing value relative to the peak, in ``(0, 1)``.

    Returns
    -------
    width : float, phase units
    """
    if n_basis < 2:
        raise InputError(None, f"needs n_basis >= 2 to derive a width, got {n_basis}", "n_basis")
    if not 0.0 < overlap < 1.0:
        raise InputError(None, f"must be in (0, 1), got {overlap!r}", "overlap")
    delta = 1.0 / (n_basis - 1)
    return float(delta / np.sqrt(-8.0 * np.log(overlap)))


# --------------------------------------------------------------------------------------
# Boundary validation
# --------------------------------------------------------------------------------------


def _as_float_array(value: ArrayLike, name: str) -> np.ndarray:
    """A new float64 copy of a numeric array-like (ints, float32, bools and lists accepted)."""
    try:
        array = np.asarray(value)
    except ValueError as exc:  # ragged nested lists
        raise InputError(None, f"is not a rectangular numeric array ({exc})", name) from None
    if array.dtype.kind not in "biuf":
        raise InputError(None, f"must be real numbers, got dtype {array.dtype}", name)
    array = array.astype(np.float64, copy=True)
    if not np.isfinite(array).all():
        bad = np.argwhere(~np.isfinite(array))[0]
        raise InputError(
            None, f"has a non-finite value at index {tuple(int(i) for i in bad)}", name
        )
    return array


def _as_phases(value: ArrayLike, name: str = "phases") -> np.ndarray:
    """Phases as a new 1-D float array in [0, 1]; a scalar becomes shape (1,)."""
    z = _as_float_array(value, name)
    if z.ndim == 0:
        z = z.reshape(1)
    if z.ndim != 1:
        raise InputError(None, f"has shape {z.shape}, expected a scalar or shape (n,)", name)
    outside = (z < 0.0) | (z > 1.0)
    if outside.any():
        bad = z[outside]
        if np.abs(bad - np.clip(bad, 0.0, 1.0)).max() > _PHASE_TOLERANCE:
            raise InputError(
                None,
                f"must lie in [0, 1], got {bad[np.argmax(np.abs(bad - 0.5))]!r} "
                "(divide times by the duration: time_to_phase)",
                name,
            )
        z = np.clip(z, 0.0, 1.0)
    return z


def _positive_float(value: float, name: str, allow_zero: bool = False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(None, f"must be a number, got {value!r}", name) from None
    if not np.isfinite(number) or number < 0.0 or (number == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InputError(None, f"must be finite and {bound}, got {value!r}", name)
    return number


def _positive_int(value: int, name: str, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise InputError(None, f"must be an integer >= {minimum}, got {value!r}", name)
    return int(value)


# --------------------------------------------------------------------------------------
# The ProMP
# --------------------------------------------------------------------------------------


class ProMP:
    """Gaussian distribution over ``D``-dimensional trajectories learned from demonstrations.

    Parameters
    ----------
    n_dims : int
        Number of trajectory dimensions ``D`` (3 for a relative position in metres).
    n_basis : int, default 20
        Number of basis functions ``B`` per dimension.
    ridge : float, default 1e-6
        Ridge coefficient of the per-demonstration least-squares fit of the weights,
        ``w = (Phi^T Phi + ridge I)^-1 Phi^T y``.
    width : float, optional
        Standard deviation of each basis function, in phase units. Default: neighbouring
        functions cross at ``overlap`` of their peak (:func:`default_width`).
    overlap : float, default 0.7
        Used only to derive the default width.
    centers : array-like, shape (n_basis,), optional
        Centres of the basis functions in phase units; default ``linspace(0, 1, n_basis)``.
    cov_reg : float, default 1e-6
        Variance (squared trajectory units) added to every diagonal entry of the learned
        weight covariance. With fewer demonstrations than weights the sample covariance is
        rank-deficient and conditioning could not meet a via-point off the demonstrated
        subspace; the regulariser is an isotropic prior that keeps ``Sigma_w`` full rank. It
        adds ``cov_reg * |phi(z)|^2`` (between ``cov_reg / B`` and ``cov_reg``) to the variance
        of each dimension at phase ``z``. Set 0 for the plain sample covariance.

    Attributes
    ----------
    weight_mean : ndarray, shape (n_dims * n_basis,)
        Mean of the weights (read-only; layout in the module docstring).
    weight_cov : ndarray, shape (n_dims * n_basis, n_dims * n_basis)
        Covariance of the weights (read-only).
    n_demos : int
        Number of demonstrations the distribution was learned from (0 before ``fit``).

    Examples
    --------
    >>> promp = ProMP(n_dims=3).fit(demos)                      # doctest: +SKIP
    >>> plan = promp.condition(0.0, start).condition(1.0, goal)  # doctest: +SKIP
    >>> plan.mean(np.linspace(0, 1, 11))                         # doctest: +SKIP
    """

    def __init__(
        self,
        n_dims: int,
        n_basis: int = 20,
        ridge: float = 1e-6,
        *,
        width: float | None = None,
        overlap: float = DEFAULT_OVERLAP,
        centers: ArrayLike | None = None,
        cov_reg: float = 1e-6,
    ) -> None:
        self.n_dims = _positive_int(n_dims, "n_dims")
        self.n_basis = _positive_int(n_basis, "n_basis")
        self.ridge = _positive_float(ridge, "ridge", allow_zero=True)
        self.cov_reg = _positive_float(cov_reg, "cov_reg", allow_zero=True)
        if centers is None:
            self.centers = np.linspace(0.0, 1.0, self.n_basis)
        else:
            self.centers = _as_float_array(centers, "centers")
            if self.centers.shape != (self.n_basis,):
                raise InputError(
                    None, f"has shape {self.centers.shape}, expected ({self.n_basis},)", "centers"
                )
        self.centers.flags.writeable = False
        if width is None:
            self.width = default_width(self.n_basis, overlap)
        else:
            self.width = _positive_float(width, "width")
        self._weight_mean: np.ndarray | None = None
        self._weight_cov: np.ndarray | None = None
        self.n_demos = 0

    # ----------------------------------------------------------------- properties

    @property
    def n_weights(self) -> int:
        """Length of the weight vector, ``n_dims * n_basis``."""
        return self.n_dims * self.n_basis

    @property
    def is_fitted(self) -> bool:
        """Whether a weight distribution is set (by ``fit``, ``condition`` or ``load``)."""
        return self._weight_mean is not None

    @property
    def weight_mean(self) -> np.ndarray:
        """Mean of the weights, shape ``(n_weights,)``, read-only."""
        return self._require_fitted()[0]

    @property
    def weight_cov(self) -> np.ndarray:
        """Covariance of the weights, shape ``(n_weights, n_weights)``, read-only."""
        return self._require_fitted()[1]

    def __repr__(self) -> str:
        state = f"fitted on {self.n_demos} demos" if self.is_fitted else "not fitted"
        return (
            f"ProMP(n_dims={self.n_dims}, n_basis={self.n_basis}, ridge={self.ridge:g}, "
            f"width={self.width:.4g}, cov_reg={self.cov_reg:g}; {state})"
        )

    # ----------------------------------------------------------------- learning

    def fit(
        self,
        trajectories: Sequence[ArrayLike],
        phases: Sequence[ArrayLike] | ArrayLike | None = None,
    ) -> ProMP:
        """Learn the weight distribution from demonstrations.

        Each demonstration is fitted by ridge regression on its own; the weight distribution
        is the mean and the unbiased (``1 / (M - 1)``) sample covariance of the ``M`` weight
        vectors, plus ``cov_reg`` on the diagonal. With one demonstration the sample
        covariance is taken as zero.

        Parameters
        ----------
        trajectories : sequence of array-like, each shape (T_i, n_dims)
            Demonstrations, e.g. positions in metres. Lengths may differ. A 1-D array is
            accepted when ``n_dims == 1``. Not modified.
        phases : sequence of array-like, each shape (T_i,), or one array-like shape (T,), optional
            Phase in ``[0, 1]`` of each sample; default ``linspace(0, 1, T_i)``. One array is
            used for every demonstration (all must then have its length).

        Returns
        -------
        self : ProMP
        """
        demos = self._check_trajectories(trajectories)
        demo_phases = self._check_fit_phases(phases, [len(y) for y in demos])
        eye = np.eye(self.n_basis)
        weights = np.empty((len(demos), self.n_weights))
        factors: dict[bytes, tuple[np.ndarray, tuple]] = {}  # one factorisation per phase grid
        for i, (y, z) in enumerate(zip(demos, demo_phases, strict=True)):
            key = z.tobytes()
            if key not in factors:
                phi = rbf_basis(z, self.centers, self.width)
                try:
                    factor = cho_factor(phi.T @ phi + self.ridge * eye)
                except LinAlgError:
                    raise InputError(
                        None,
                        f"trajectory {i} ({len(z)} samples) does not determine "
                        f"{self.n_basis} weights; use a positive ridge",
                        "trajectories",
                    ) from None
                factors[key] = (phi, factor)
            phi, factor = factors[key]
            w = cho_solve(factor, phi.T @ y)  # (B, D)
            weights[i] = w.T.ravel()  # block per dimension
        mean = weights.mean(axis=0)
        if len(demos) > 1:
            centred = weights - mean
            cov = centred.T @ centred / (len(demos) - 1)
        else:
            cov = np.zeros((self.n_weights, self.n_weights))
        cov[np.diag_indices_from(cov)] += self.cov_reg
        self._set_weights(mean, cov)
        self.n_demos = len(demos)
        return self

    # ----------------------------------------------------------------- queries

    def mean(self, phases: ArrayLike) -> np.ndarray:
        """Mean trajectory.

        Parameters
        ----------
        phases : float or array-like, shape (n,)
            Phases in ``[0, 1]``.

        Returns
        -------
        mean : ndarray, shape (n, n_dims), trajectory units
        """
        mu, _ = self._require_fitted()
        phi = self._basis(phases)
        return phi @ mu.reshape(self.n_dims, self.n_basis).T

    def cov(self, phases: ArrayLike) -> np.ndarray:
        """Covariance across dimensions at each phase, ``Psi(z) Sigma_w Psi(z)^T``.

        Parameters
        ----------
        phases : float or array-like, shape (n,)
            Phases in ``[0, 1]``.

        Returns
        -------
        cov : ndarray, shape (n, n_dims, n_dims), squared trajectory units
            Symmetric at every phase.
        """
        _, sigma = self._require_fitted()
        phi = self._basis(phases)
        d, b = self.n_dims, self.n_basis
        left = np.einsum("nb,dbk->ndk", phi, sigma.reshape(d, b, d * b))  # (n, D, D*B)
        cov = np.einsum("ndec,nc->nde", left.reshape(-1, d, d, b), phi)
        return 0.5 * (cov + cov.transpose(0, 2, 1))

    def std(self, phases: ArrayLike) -> np.ndarray:
        """Standard deviation of each dimension at each phase.

        Parameters
        ----------
        phases : float or array-like, shape (n,)
            Phases in ``[0, 1]``.

        Returns
        -------
        std : ndarray, shape (n, n_dims), trajectory units
        """
        variances = np.diagonal(self.cov(phases), axis1=1, axis2=2)
        return np.sqrt(np.maximum(variances, 0.0))

    def mean_velocity(self, phases: ArrayLike, duration: float = 1.0) -> np.ndarray:
        """Mean velocity ``d mean / dt = (d mean / dz) / duration``.

        Parameters
        ----------
        phases : float or array-like, shape (n,)
            Phases in ``[0, 1]``.
        duration : float, default 1.0, seconds
            Duration of the motion.

        Returns
        -------
        velocity : ndarray, shape (n, n_dims), trajectory units per second
        """
        mu, _ = self._require_fitted()
        duration = _positive_float(duration, "duration")
        dphi = rbf_basis_derivative(_as_phases(phases), self.centers, self.width)
        return dphi @ mu.reshape(self.n_dims, self.n_basis).T / duration

    def sample(
        self,
        phases: ArrayLike,
        n: int = 1,
        rng: np.random.Generator | int | None = None,
    ) -> np.ndarray:
        """Draw trajectories from the distribution.

        Weights are drawn as ``mu_w + V sqrt(max(lambda, 0)) e`` with ``e ~ N(0, I)`` from the
        eigendecomposition ``Sigma_w = V diag(lambda) V^T``, which works for singular
        covariances too.

        Parameters
        ----------
        phases : float or array-like, shape (n_phases,)
            Phases in ``[0, 1]``.
        n : int, default 1
            Number of trajectories.
        rng : numpy.random.Generator or int or None
            Random generator or seed (passed to ``numpy.random.default_rng``).

        Returns
        -------
        samples : ndarray, shape (n, n_phases, n_dims), trajectory units
        """
        mu, sigma = self._require_fitted()
        n = _positive_int(n, "n")
        phi = self._basis(phases)
        generator = np.random.default_rng(rng)
        eigenvalues, eigenvectors = np.linalg.eigh(sigma)
        root = eigenvectors * np.sqrt(np.maximum(eigenvalues, 0.0))
        w = mu + generator.standard_normal((n, self.n_weights)) @ root.T
        return np.einsum("nb,sdb->snd", phi, w.reshape(n, self.n_dims, self.n_basis))

    # ----------------------------------------------------------------- conditioning

    def condition(
        self,
        phase: float | ArrayLike,
        y: ArrayLike,
        cov: float | ArrayLike = OBSERVATION_VARIANCE,
        *,
        dims: Sequence[int] | None = None,
    ) -> ProMP:
        """Distribution given an observation ``y`` of the trajectory at ``phase``.

        A new ProMP; this one is unchanged. With an array of phases this is
        :meth:`condition_many`.

        Parameters
        ----------
        phase : float or array-like, shape (1,) or (m,)
            Phase of the observation, in ``[0, 1]``.
        y : array-like, shape (d,) (or (m, d) for m phases), trajectory units
            Observed values of the ``d`` observed dimensions (all ``n_dims`` by default).
        cov : float or array-like, shape (d,) or (d, d), squared trajectory units
            Observation noise covariance ``R``: a variance for every observed dimension, one
            per dimension, or a full covariance. Default :data:`OBSERVATION_VARIANCE`. Zero is
            allowed while ``Sigma_w`` is full rank (``cov_reg > 0``).
        dims : sequence of int, optional
            Indices of the observed dimensions, e.g. ``[2]`` for height only. The other
            dimensions move through the learned cross-covariance.

        Returns
        -------
        conditioned : ProMP
        """
        return self._condition(_as_phases(phase, "phase"), y, cov, dims)

    def condition_many(
        self,
        phases: ArrayLike,
        ys: ArrayLike,
        covs: float | ArrayLike = OBSERVATION_VARIANCE,
        *,
        dims: Sequence[int] | None = None,
    ) -> ProMP:
        """Distribution given several observations at once (via-points).

        The exact Gaussian posterior of the weights given the ``m * d`` observed scalars
        ``y = H w + e``, ``e ~ N(0, R)``::

            G = Sigma_w H^T                       (n_weights, m d), computed once
            C = H G + R = L L^T                   Cholesky; no explicit inverse
            mu_w'    = mu_w + G C^-1 (y - H mu_w)
            Sigma_w' = Sigma_w - V^T V,  V = L^-1 G^T, then symmetrised

        This costs ``O(n_weights^2 m d)``, never ``O(n_weights^3)``. The result equals
        conditioning on the observations one after another, in any order.

        Parameters
        ----------
        phases : array-like, shape (m,)
            Phases of the observations, in ``[0, 1]``.
        ys : array-like, shape (m, d) (or (d,) when m == 1, (m,) when d == 1)
            Observed values, trajectory units.
        covs : float or array-like, shape (d,), (d, d) or (m, d, d)
            Observation noise covariance: a variance, one variance per dimension, one
            covariance shared by all observations, or one covariance per observation.
            Squared trajectory units; default :data:`OBSERVATION_VARIANCE`.
        dims : sequence of int, optional
            Indices of the observed dimensions (default all).

        Returns
        -------
        conditioned : ProMP
        """
        return self._condition(_as_phases(phases, "phases"), ys, covs, dims)

    def _condition(
        self,
        z: np.ndarray,
        ys: ArrayLike,
        covs: float | ArrayLike,
        dims: Sequence[int] | None,
    ) -> ProMP:
        """:meth:`condition_many` for validated phases ``z``, shape (m,)."""
        mu, sigma = self._require_fitted()
        m = z.size
        observed = self._check_dims(dims)
        d = observed.size
        y = self._check_observations(ys, m, d)
        noise = self._check_noise(covs, m, d)

        phi = rbf_basis(z, self.centers, self.width)  # (m, B)
        n_w, big_d, b = self.n_weights, self.n_dims, self.n_basis
        if dims is None:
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
        return self._with_weights(new_mean, new_cov)

    # ----------------------------------------------------------------- phase estimation

    def log_likelihood(
        self,
        phase: float | ArrayLike,
        y: ArrayLike,
        cov: float | ArrayLike = OBSERVATION_VARIANCE,
    ) -> float | np.ndarray:
        """Log density of an observed point under the distribution at ``phase``.

        ``log N(y; mean(z), cov(z) + R)`` with ``R`` the observation noise.

        Parameters
        ----------
        phase : float or array-like, shape (n,)
            Phases in ``[0, 1]``.
        y : array-like, shape (n_dims,) or (n, n_dims), trajectory units
            Observed point (one for all phases, or one per phase).
        cov : float or array-like, shape (n_dims,) or (n_dims, n_dims)
            Observation noise covariance ``R``, squared trajectory units.

        Returns
        -------
        log_likelihood : float for a scalar phase, else ndarray shape (n,)
        """
        scalar = np.ndim(phase) == 0
        z = _as_phases(phase, "phase")
        point = self._check_point(y, z.size)
        noise = self._check_noise(cov, 1, self.n_dims)[0]
        total = self.cov(z) + noise
        chol = _stacked_cholesky(total)
        residual = point - self.mean(z)
        white = np.linalg.solve(chol, residual[..., None])[..., 0]
        log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        result = -0.5 * ((white**2).sum(axis=1) + log_det + self.n_dims * np.log(2.0 * np.pi))
        return float(result[0]) if scalar else result

    def estimate_phase(
        self,
        y: ArrayLike,
        grid: int | ArrayLike = 201,
        cov: float | ArrayLike = OBSERVATION_VARIANCE,
        criterion: str = "mahalanobis",
    ) -> float:
        """Phase at which an observed point fits the distribution best: where on it the point is.

        A search over ``grid`` followed by a bounded scalar refinement (Brent) between the
        grid neighbours of the best grid phase; the refinement is kept only if it scores better.

        Parameters
        ----------
        y : array-like, shape (n_dims,), trajectory units
            Observed point.
        grid : int or array-like, shape (n_grid,), default 201
            Number of evenly spaced phases in ``[0, 1]``, or the phases themselves.
        cov : float or array-like, shape (n_dims,) or (n_dims, n_dims)
            Observation noise covariance ``R``, squared trajectory units.
        criterion : {"mahalanobis", "likelihood"}, default "mahalanobis"
            ``"mahalanobis"`` minimises the Mahalanobis distance from ``y`` to the mean under
            ``cov(z) + R``. ``"likelihood"`` maximises :meth:`log_likelihood`, the
            maximum-likelihood phase; it adds ``log det(cov(z) + R)`` to the distance and so
            is pulled toward phases of small variance (the conditioned start and goal, or
            where the demonstrations agree): a point on the mean at ``z = 0.1`` of spread-out
            starts can score best near ``z = 0.3``. The Mahalanobis criterion returns the
            phase of a point on the mean trajectory (distance zero there), which is what
            progress ``k`` along the trajectory needs; it is ambiguous only where the mean
            passes the same point twice or stands still.

        Returns
        -------
        phase : float in [0, 1]
        """
        if criterion not in ("mahalanobis", "likelihood"):
            raise InputError(
                None, f"must be 'mahalanobis' or 'likelihood', got {criterion!r}", "criterion"
            )
        point = self._check_point(y, 1)[0]
        if isinstance(grid, int | np.integer) and not isinstance(grid, bool):
            zs = np.linspace(0.0, 1.0, _positive_int(grid, "grid", minimum=2))
        else:
            zs = np.unique(_as_phases(grid, "grid"))
            if zs.size == 0:
                raise InputError(None, "is empty", "grid")
        noise = self._check_noise(cov, 1, self.n_dims)[0]

        def score(z: np.ndarray) -> np.ndarray:
            total = self.cov(z) + noise
            chol = _stacked_cholesky(total)
            white = np.linalg.solve(chol, (point - self.mean(z))[..., None])[..., 0]
            value = 0.5 * (white**2).sum(axis=1)
            if criterion == "likelihood":
                value = value + np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
            return value  # to be minimised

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

    # ----------------------------------------------------------------- persistence

    def save(self, path: str | os.PathLike) -> None:
        """Write the distribution and its basis to an ``.npz`` file, atomically.

        The file is written next to ``path`` under a temporary name and moved into place,
        so ``path`` never holds a half-written file.

        Parameters
        ----------
        path : str or os.PathLike
            Destination, written as given (no suffix added).
        """
        mu, sigma = self._require_fitted()
        target = Path(path)
        arrays = {
            "format": np.array(_FORMAT),
            "version": np.array(_FORMAT_VERSION),
            "n_dims": np.array(self.n_dims),
            "n_basis": np.array(self.n_basis),
            "ridge": np.array(self.ridge),
            "cov_reg": np.array(self.cov_reg),
            "width": np.array(self.width),
            "centers": np.array(self.centers),
            "n_demos": np.array(self.n_demos),
            "weight_mean": np.array(mu),
            "weight_cov": np.array(sigma),
        }
        handle = tempfile.NamedTemporaryFile(
            dir=target.parent, prefix=f".{target.name}.", suffix=".tmp", delete=False
        )
        try:
            with handle:
                np.savez(handle, **arrays)
            os.replace(handle.name, target)
        except BaseException:
            Path(handle.name).unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: str | os.PathLike) -> ProMP:
        """Read a distribution written by :meth:`save`.

        Parameters
        ----------
        path : str or os.PathLike

        Returns
        -------
        promp : ProMP

        Raises
        ------
        taskverify.errors.InputError
            The file is missing or unreadable, or a key is missing, of the wrong shape or
            not finite; the message names the file and the key.
        """
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
        except FileNotFoundError:
            raise InputError(path, "no such file") from None
        except Exception as exc:  # zipfile, zlib and NumPy's format readers raise many kinds
            raise InputError(path, f"is not a readable .npz file ({exc})") from None

        def get(key: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
            if key not in arrays:
                raise InputError(path, "missing key", key)
            value = arrays[key]
            if key == "format":
                return value
            if value.dtype.kind not in "biuf":
                raise InputError(path, f"must be numeric, got dtype {value.dtype}", key)
            if shape is not None and value.shape != shape:
                raise InputError(path, f"has shape {value.shape}, expected {shape}", key)
            if not np.all(np.isfinite(value)):
                raise InputError(path, "has non-finite values", key)
            return value

        fmt = get("format")
        if fmt.shape != () or str(fmt) != _FORMAT:
            raise InputError(path, f"is not a {_FORMAT} file (format={fmt!r})", "format")
        version = int(get("version", ()))
        if version != _FORMAT_VERSION:
            raise InputError(path, f"unsupported version {version}", "version")
        n_dims = int(get("n_dims", ()))
        n_basis = int(get("n_basis", ()))
        if n_dims < 1 or n_basis < 1:
            raise InputError(path, f"n_dims={n_dims}, n_basis={n_basis} must be >= 1", "n_dims")
        n_w = n_dims * n_basis
        try:
            promp = cls(
                n_dims,
                n_basis,
                float(get("ridge", ())),
                width=float(get("width", ())),
                centers=get("centers", (n_basis,)),
                cov_reg=float(get("cov_reg", ())),
            )
        except InputError as exc:
            raise InputError(path, exc.problem, exc.field) from None
        mean = get("weight_mean", (n_w,)).astype(float)
        cov = get("weight_cov", (n_w, n_w)).astype(float)
        if not np.allclose(cov, cov.T, rtol=1e-10, atol=1e-14):
            raise InputError(path, "is not symmetric", "weight_cov")
        eig = np.linalg.eigvalsh(cov)
        if eig.min() < -1e-9 * max(1.0, float(np.abs(eig).max())):
            # a covariance with a negative variance would make conditioning and sampling
            # produce NaN far from here
            raise InputError(
                path, f"is not positive semi-definite (eigenvalue {eig.min():.3g})", "weight_cov"
            )
        promp._set_weights(mean, cov)
        promp.n_demos = int(get("n_demos", ()))
        return promp

    # ----------------------------------------------------------------- internals

    def _require_fitted(self) -> tuple[np.ndarray, np.ndarray]:
        if self._weight_mean is None or self._weight_cov is None:
            raise RuntimeError("this ProMP has no distribution yet; call fit(trajectories)")
        return self._weight_mean, self._weight_cov

    def _set_weights(self, mean: np.ndarray, cov: np.ndarray, copy: bool = True) -> None:
        mean = np.array(mean, dtype=float, copy=copy)
        cov = np.array(cov, dtype=float, copy=copy)
        mean.flags.writeable = False
        cov.flags.writeable = False
        self._weight_mean, self._weight_cov = mean, cov

    def _with_weights(self, mean: np.ndarray, cov: np.ndarray) -> ProMP:
        new = object.__new__(ProMP)
        new.__dict__.update(self.__dict__)  # the configuration is immutable (centres read-only)
        new._set_weights(mean, cov, copy=False)  # freshly computed arrays, owned by `new`
        return new

    def _basis(self, phases: ArrayLike) -> np.ndarray:
        return rbf_basis(_as_phases(phases), self.centers, self.width)

    def _check_trajectories(self, trajectories: Sequence[ArrayLike]) -> list[np.ndarray]:
        if isinstance(trajectories, np.ndarray) and trajectories.ndim in (2, 3):
            trajectories = list(trajectories) if trajectories.ndim == 3 else [trajectories]
        if not isinstance(trajectories, Sequence) or isinstance(trajectories, str | bytes):
            raise InputError(
                None,
                f"must be a list of (T, {self.n_dims}) arrays, got {type(trajectories).__name__}",
                "trajectories",
            )
        if len(trajectories) == 0:
            raise InputError(None, "is empty; need at least one demonstration", "trajectories")
        demos = []
        for i, trajectory in enumerate(trajectories):
            y = _as_float_array(trajectory, f"trajectories[{i}]")
            if y.ndim == 1 and self.n_dims == 1:
                y = y[:, None]
            if y.ndim != 2 or y.shape[1] != self.n_dims or y.shape[0] == 0:
                raise InputError(
                    None,
                    f"trajectory {i} has shape {y.shape}, expected (T, {self.n_dims})",
                    "trajectories",
                )
            demos.append(y)
        return demos

    def _check_fit_phases(
        self, phases: Sequence[ArrayLike] | ArrayLike | None, lengths: list[int]
    ) -> list[np.ndarray]:
        if phases is None:
            for i, length in enumerate(lengths):
                if length < 2:
                    raise InputError(
                        None,
                        f"trajectory {i} has {length} sample; default phases need >= 2",
                        "trajectories",
                    )
            return [np.linspace(0.0, 1.0, length) for length in lengths]
        if isinstance(phases, np.ndarray) and phases.ndim == 1:
            per_demo = [phases] * len(lengths)
        elif isinstance(phases, Sequence) and len(phases) and np.ndim(phases[0]) == 0:
            per_demo = [phases] * len(lengths)  # one flat list for every demonstration
        else:
            per_demo = list(phases)
        if len(per_demo) != len(lengths):
            raise InputError(
                None, f"has {len(per_demo)} entries for {len(lengths)} trajectories", "phases"
            )
        checked = []
        for i, (z, length) in enumerate(zip(per_demo, lengths, strict=True)):
            z = _as_phases(z, f"phases[{i}]")
            if z.size != length:
                raise InputError(
                    None,
                    f"has {z.size} phases for a trajectory of {length} samples",
                    f"phases[{i}]",
                )
            checked.append(z)
        return checked

    def _check_dims(self, dims: Sequence[int] | None) -> np.ndarray:
        if dims is None:
            return np.arange(self.n_dims)
        observed = np.asarray(dims)
        if observed.ndim == 0:
            observed = observed.reshape(1)
        if (
            observed.ndim != 1
            or observed.size == 0
            or observed.dtype.kind not in "iu"
            or np.any(observed < 0)
            or np.any(observed >= self.n_dims)
            or np.unique(observed).size != observed.size
        ):
            raise InputError(
                None,
                f"must be distinct integers in [0, {self.n_dims}), got {dims!r}",
                "dims",
            )
        return observed.astype(int)

    def _check_observations(self, ys: ArrayLike, m: int, d: int) -> np.ndarray:
        y = _as_float_array(ys, "y")
        if y.ndim == 1 and m == 1 and y.size == d:
            y = y[None, :]
        elif y.ndim == 1 and d == 1 and y.size == m:
            y = y[:, None]
        elif y.ndim == 0 and m == 1 and d == 1:
            y = y.reshape(1, 1)
        if y.shape != (m, d):
            raise InputError(
                None,
                f"has shape {y.shape}, expected ({m}, {d}) for {m} phase(s) and {d} observed "
                "dimension(s)",
                "y",
            )
        return y

    def _check_point(self, y: ArrayLike, n: int) -> np.ndarray:
        point = _as_float_array(y, "y")
        if point.shape == (self.n_dims,):
            return np.broadcast_to(point, (n, self.n_dims))
        if point.shape != (n, self.n_dims):
            raise InputError(
                None,
                f"has shape {point.shape}, expected ({self.n_dims},) or ({n}, {self.n_dims})",
                "y",
            )
        return point

    def _check_noise(self, cov: float | ArrayLike, m: int, d: int) -> np.ndarray:
        """Observation noise as ``(m, d, d)`` symmetric PSD matrices."""
        if isinstance(cov, float | int) and not isinstance(cov, bool) and 0.0 <= cov < np.inf:
            return np.repeat(cov * np.eye(d)[None], m, axis=0)  # the common case, fast
        r = _as_float_array(cov, "cov")
        if r.ndim == 0 or r.shape == (d,):
            if np.any(r < 0.0):
                raise InputError(
                    None, f"must be positive semi-definite (variances >= 0), got {cov!r}", "cov"
                )
            return np.repeat((r * np.eye(d))[None], m, axis=0)
        if r.shape == (d, d):
            r = np.repeat(r[None], m, axis=0)
        elif r.shape != (m, d, d):
            raise InputError(
                None,
                f"has shape {r.shape}, expected a scalar, ({d},), ({d}, {d}) or ({m}, {d}, {d})",
                "cov",
            )
        scale = max(1.0, float(np.abs(r).max()))
        if np.abs(r - r.transpose(0, 2, 1)).max() > 1e-12 * scale:
            raise InputError(None, "must be symmetric", "cov")
        if np.linalg.eigvalsh(r).min() < -1e-12 * scale:
            raise InputError(None, "must be positive semi-definite (variances >= 0)", "cov")
        return r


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
