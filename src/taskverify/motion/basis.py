"""The ProMP's basis: normalised Gaussian radial basis functions over the phase.

The phase is time divided by the duration of the motion, ``z = t / duration``
(:func:`time_to_phase`), in ``[0, 1]``. Each trajectory dimension is a weighted sum of the
``B`` functions ``phi_j(z)``; their derivatives give velocities.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from taskverify.errors import InputError
from taskverify.motion.checks import as_float_array, positive_float

DEFAULT_OVERLAP = 0.7
"""Value at which neighbouring basis functions cross, relative to their peak (default width)."""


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
    duration = positive_float(duration, "duration")
    return as_float_array(times, "times") / duration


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
