"""Angle wrapping and symmetry-aware angular distances (pure NumPy).

An object with in-plane symmetry of order ``n`` looks the same after a rotation by
``2*pi/n``: a square peg has order 4, an axis (a cylinder's projected axis) order 2, an
object with no symmetry order 1. Its angle is only defined modulo that period, so angles
are wrapped to ``[-period/2, period/2)`` and errors measured modulo the period.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def symmetry_period(order: int) -> float:
    """Period of the in-plane angle, radians, for symmetry order ``order >= 1``."""
    if isinstance(order, bool) or int(order) != order or order < 1:
        raise ValueError(f"symmetry order must be an integer >= 1, got {order!r}")
    return TWO_PI / int(order)


def wrap_angle(theta, period: float = TWO_PI):
    """Wrap ``theta`` (scalar or array, radians) into ``[-period/2, period/2)``."""
    theta = np.asarray(theta, dtype=np.float64)
    wrapped = np.mod(theta + period / 2.0, period) - period / 2.0
    # np.mod can return `period` for tiny negative inputs through rounding.
    wrapped = np.where(wrapped >= period / 2.0, wrapped - period, wrapped)
    return wrapped if wrapped.ndim else float(wrapped)


def wrap_to_symmetry(theta, order: int = 1):
    """Wrap an in-plane angle to the symmetry period of an order-``order`` object."""
    return wrap_angle(theta, symmetry_period(order))


def angular_difference(a, b, order: int = 1):
    """Signed smallest difference ``a - b`` modulo the symmetry period, radians."""
    return wrap_angle(np.asarray(a, float) - np.asarray(b, float), symmetry_period(order))


def angular_distance(a, b, order: int = 1):
    """Unsigned symmetry-aware distance between angles, in ``[0, period/2]`` radians."""
    return np.abs(angular_difference(a, b, order))


def circular_mean(angles, order: int = 1, weights=None) -> float:
    """Mean of angles with period ``2*pi/order`` (maps to the circle by ``order * angle``)."""
    angles = np.asarray(angles, dtype=np.float64).ravel()
    if angles.size == 0:
        raise ValueError("circular_mean of no angles")
    w = np.ones_like(angles) if weights is None else np.asarray(weights, float).ravel()
    z = np.sum(w * np.exp(1j * order * angles))
    return float(wrap_to_symmetry(np.angle(z) / order, order))
