"""Smooth approach paths and human-like timing (pure NumPy).

A demonstrated approach is a cubic Bezier curve from a start point to a *pre-goal* point
straight above the goal (its last control point lies further along the target's axis, so
the curve arrives moving along the axis), followed by the straight final approach from the
pre-goal to the goal. Paths are sampled densely and re-parameterised by arc length; a
random, monotone time warp (a minimum-jerk speed profile modulated by a slow random wave)
then says where along the path each frame is, so speed varies within and between
demonstrations and frames crowd where the person slows down near the goal.
"""

from __future__ import annotations

import numpy as np


def bezier(control: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Cubic Bezier curve: ``control`` (4, 3) points, parameters ``s`` (N,) -> (N, 3)."""
    s = np.asarray(s, float)[:, None]
    p0, p1, p2, p3 = np.asarray(control, float)
    return ((1 - s) ** 3) * p0 + 3 * ((1 - s) ** 2) * s * p1 + 3 * (1 - s) * s**2 * p2 + s**3 * p3


def approach_polyline(
    start, pre, goal, axis, rng: np.random.Generator, n_curve: int = 120, n_line: int = 40
) -> tuple[np.ndarray, int]:
    """Dense samples of an approach path and the index of the pre-goal point.

    Parameters
    ----------
    start, pre, goal : array (3,)
        Start, pre-goal and goal positions, metres (world).
    axis : array (3,)
        Unit direction from the goal toward the pre-goal (the target's axis).
    rng : Generator
        Draws the two inner control points: the first bends the path sideways, the second
        lies 4-10 cm further along ``axis`` above the pre-goal.

    Returns
    -------
    points : array (n_curve + n_line, 3)
    pre_index : int
        Index of the pre-goal point in ``points``.
    """
    start, pre, goal, axis = (np.asarray(a, float) for a in (start, pre, goal, axis))
    d = pre - start
    side = np.cross(axis, d)
    side = side / (np.linalg.norm(side) + 1e-12)
    p1 = (
        start
        + 0.35 * d
        + side * rng.uniform(-0.6, 0.6) * np.linalg.norm(d) * 0.5
        + axis * rng.uniform(0.0, 0.06)
    )
    p2 = pre + axis * rng.uniform(0.04, 0.10)
    curve = bezier(np.stack([start, p1, p2, pre]), np.linspace(0.0, 1.0, n_curve))
    line = pre + (goal - pre) * np.linspace(0.0, 1.0, n_line + 1)[1:, None]
    return np.concatenate([curve, line]), n_curve - 1


def arc_length(points: np.ndarray) -> np.ndarray:
    """Cumulative arc length of a polyline (N, 3), normalised to [0, 1], shape (N,)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    return cum / max(cum[-1], 1e-12)


def sample_polyline(points: np.ndarray, s_points: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc-length fractions ``s`` (M,) along a polyline, shape (M, 3)."""
    return np.stack([np.interp(s, s_points, points[:, k]) for k in range(3)], axis=1)


def time_warp(n: int, rng: np.random.Generator, hold_fraction: float = 0.0) -> np.ndarray:
    """Path fractions (n,) in [0, 1], non-decreasing, for ``n`` frames at a constant rate.

    The speed along the path is a minimum-jerk bell ``30 t^2 (1 - t)^2`` plus a small
    floor, modulated by a random slow wave and skewed by a random power, so that the motion
    starts and ends gently at a speed that varies; the last ``hold_fraction`` of the frames
    hold still at the goal.
    """
    if n < 1:
        return np.zeros(0)
    if n == 1:
        return np.ones(1)
    n_hold = round(hold_fraction * n)
    n_move = max(2, n - n_hold)
    fine = np.linspace(0.0, 1.0, 400)
    warp = fine ** rng.uniform(0.75, 1.35)
    speed = 30 * warp**2 * (1 - warp) ** 2 + rng.uniform(0.05, 0.25)
    speed *= 1.0 + 0.3 * np.sin(2 * np.pi * rng.uniform(0.5, 1.8) * fine + rng.uniform(0, 6.3))
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]))])
    cum /= cum[-1]
    u = np.interp(np.linspace(0.0, 1.0, n_move), fine, cum)
    return np.concatenate([u, np.ones(n - n_move)])[:n]


def closest_phase(
    points: np.ndarray, s_points: np.ndarray, p: np.ndarray, max_distance: float
) -> float | None:
    """Arc-length fraction of the polyline point closest to ``p`` (3,), or None if the
    polyline is farther than ``max_distance`` (metres) from it."""
    a, b = points[:-1], points[1:]
    ab = b - a
    t = np.clip(
        np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18),
        0.0,
        1.0,
    )
    proj = a + ab * t[:, None]
    dist = np.linalg.norm(proj - p, axis=1)
    i = int(np.argmin(dist))
    if dist[i] > max_distance:
        return None
    return float(s_points[i] + t[i] * (s_points[i + 1] - s_points[i]))
