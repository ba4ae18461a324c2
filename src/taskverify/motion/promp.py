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

Modules
-------
This module holds the distribution: fitting it to demonstrations and querying it. The
basis functions are in :mod:`~taskverify.motion.basis`, conditioning and phase estimation
in :mod:`~taskverify.motion.inference`, the file format in
:mod:`~taskverify.motion.persistence` and the checks of what callers hand in in
:mod:`~taskverify.motion.checks`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import LinAlgError, cho_factor, cho_solve

from taskverify.errors import InputError
from taskverify.motion import inference
from taskverify.motion.basis import DEFAULT_OVERLAP, default_width, rbf_basis, rbf_basis_derivative
from taskverify.motion.checks import (
    as_float_array,
    as_phases,
    check_dims,
    check_fit_phases,
    check_noise,
    check_observations,
    check_point,
    check_trajectories,
    positive_float,
    positive_int,
)
from taskverify.motion.inference import OBSERVATION_VARIANCE
from taskverify.motion.persistence import PrompFile, write_promp

__all__ = ["ProMP"]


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
        self.n_dims = positive_int(n_dims, "n_dims")
        self.n_basis = positive_int(n_basis, "n_basis")
        self.ridge = positive_float(ridge, "ridge", allow_zero=True)
        self.cov_reg = positive_float(cov_reg, "cov_reg", allow_zero=True)
        if centers is None:
            self.centers = np.linspace(0.0, 1.0, self.n_basis)
        else:
            self.centers = as_float_array(centers, "centers")
            if self.centers.shape != (self.n_basis,):
                raise InputError(
                    None, f"has shape {self.centers.shape}, expected ({self.n_basis},)", "centers"
                )
        self.centers.flags.writeable = False
        if width is None:
            self.width = default_width(self.n_basis, overlap)
        else:
            self.width = positive_float(width, "width")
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
        demos = check_trajectories(trajectories, self.n_dims)
        demo_phases = check_fit_phases(phases, [len(y) for y in demos])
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
        duration = positive_float(duration, "duration")
        dphi = rbf_basis_derivative(as_phases(phases), self.centers, self.width)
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
        n = positive_int(n, "n")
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
        return self._condition(as_phases(phase, "phase"), y, cov, dims)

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
        ``y = H w + e``, ``e ~ N(0, R)``
        (:func:`~taskverify.motion.inference.condition_weights`), in
        ``O(n_weights^2 m d)``. The result equals conditioning on the observations one
        after another, in any order.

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
        return self._condition(as_phases(phases, "phases"), ys, covs, dims)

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
        observed = check_dims(dims, self.n_dims)
        d = observed.size
        y = check_observations(ys, m, d)
        noise = check_noise(covs, m, d)

        phi = rbf_basis(z, self.centers, self.width)  # (m, B)
        new_mean, new_cov = inference.condition_weights(
            mu, sigma, phi, None if dims is None else observed, y, noise
        )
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
        z = as_phases(phase, "phase")
        point = check_point(y, z.size, self.n_dims)
        noise = check_noise(cov, 1, self.n_dims)[0]
        result = inference.log_density(self.mean(z), self.cov(z), point, noise)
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
        point = check_point(y, 1, self.n_dims)[0]
        if isinstance(grid, int | np.integer) and not isinstance(grid, bool):
            zs = np.linspace(0.0, 1.0, positive_int(grid, "grid", minimum=2))
        else:
            zs = np.unique(as_phases(grid, "grid"))
            if zs.size == 0:
                raise InputError(None, "is empty", "grid")
        noise = check_noise(cov, 1, self.n_dims)[0]
        return inference.estimate_phase(self.mean, self.cov, point, zs, noise, criterion)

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
        write_promp(self, path)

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
        data = PrompFile(path)
        n_dims, n_basis = data.sizes()
        try:
            promp = cls(
                n_dims,
                n_basis,
                float(data.get("ridge", ())),
                width=float(data.get("width", ())),
                centers=data.get("centers", (n_basis,)),
                cov_reg=float(data.get("cov_reg", ())),
            )
        except InputError as exc:
            raise InputError(path, exc.problem, exc.field) from None
        promp._set_weights(*data.weights(promp.n_weights))
        promp.n_demos = int(data.get("n_demos", ()))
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
        return rbf_basis(as_phases(phases), self.centers, self.width)
