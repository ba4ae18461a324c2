"""Checks at the boundary of :class:`~taskverify.motion.promp.ProMP`: the arrays a caller
hands in (trajectories, phases, observations, noise covariances, dimension indices), each
copied to float64 and checked once, with an :class:`~taskverify.errors.InputError` that
names the argument and shows the offending shape or value."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from taskverify.errors import InputError

PHASE_TOLERANCE = 1e-9  # phases this far outside [0, 1] are clipped (round-off of k + dk)


def as_float_array(value: ArrayLike, name: str) -> np.ndarray:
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


def as_phases(value: ArrayLike, name: str = "phases") -> np.ndarray:
    """Phases as a new 1-D float array in [0, 1]; a scalar becomes shape (1,)."""
    z = as_float_array(value, name)
    if z.ndim == 0:
        z = z.reshape(1)
    if z.ndim != 1:
        raise InputError(None, f"has shape {z.shape}, expected a scalar or shape (n,)", name)
    outside = (z < 0.0) | (z > 1.0)
    if outside.any():
        bad = z[outside]
        if np.abs(bad - np.clip(bad, 0.0, 1.0)).max() > PHASE_TOLERANCE:
            raise InputError(
                None,
                f"must lie in [0, 1], got {bad[np.argmax(np.abs(bad - 0.5))]!r} "
                "(divide times by the duration: time_to_phase)",
                name,
            )
        z = np.clip(z, 0.0, 1.0)
    return z


def positive_float(value: float, name: str, allow_zero: bool = False) -> float:
    """``value`` as a finite float above zero (or at least zero with ``allow_zero``)."""
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        raise InputError(None, f"must be a number, got {value!r}", name) from None
    if not np.isfinite(number) or number < 0.0 or (number == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InputError(None, f"must be finite and {bound}, got {value!r}", name)
    return number


def positive_int(value: int, name: str, minimum: int = 1) -> int:
    """``value`` as an int of at least ``minimum`` (a bool is refused)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise InputError(None, f"must be an integer >= {minimum}, got {value!r}", name)
    return int(value)


def check_trajectories(trajectories: Sequence[ArrayLike], n_dims: int) -> list[np.ndarray]:
    """Demonstrations as float arrays, each (T_i, n_dims) with T_i >= 1; one (T, n_dims)
    array or a (M, T, n_dims) stack is accepted too, and 1-D ones when ``n_dims`` is 1."""
    if isinstance(trajectories, np.ndarray) and trajectories.ndim in (2, 3):
        trajectories = list(trajectories) if trajectories.ndim == 3 else [trajectories]
    if not isinstance(trajectories, Sequence) or isinstance(trajectories, str | bytes):
        raise InputError(
            None,
            f"must be a list of (T, {n_dims}) arrays, got {type(trajectories).__name__}",
            "trajectories",
        )
    if len(trajectories) == 0:
        raise InputError(None, "is empty; need at least one demonstration", "trajectories")
    demos = []
    for i, trajectory in enumerate(trajectories):
        y = as_float_array(trajectory, f"trajectories[{i}]")
        if y.ndim == 1 and n_dims == 1:
            y = y[:, None]
        if y.ndim != 2 or y.shape[1] != n_dims or y.shape[0] == 0:
            raise InputError(
                None,
                f"trajectory {i} has shape {y.shape}, expected (T, {n_dims})",
                "trajectories",
            )
        demos.append(y)
    return demos


def check_fit_phases(
    phases: Sequence[ArrayLike] | ArrayLike | None, lengths: list[int]
) -> list[np.ndarray]:
    """The phases of each demonstration of ``lengths`` samples: ``linspace(0, 1, T_i)`` by
    default, one flat array for all, or one array per demonstration."""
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
        z = as_phases(z, f"phases[{i}]")
        if z.size != length:
            raise InputError(
                None,
                f"has {z.size} phases for a trajectory of {length} samples",
                f"phases[{i}]",
            )
        checked.append(z)
    return checked


def check_dims(dims: Sequence[int] | None, n_dims: int) -> np.ndarray:
    """Indices of the observed dimensions, distinct, in ``[0, n_dims)`` (all for None)."""
    if dims is None:
        return np.arange(n_dims)
    observed = np.asarray(dims)
    if observed.ndim == 0:
        observed = observed.reshape(1)
    if (
        observed.ndim != 1
        or observed.size == 0
        or observed.dtype.kind not in "iu"
        or np.any(observed < 0)
        or np.any(observed >= n_dims)
        or np.unique(observed).size != observed.size
    ):
        raise InputError(
            None,
            f"must be distinct integers in [0, {n_dims}), got {dims!r}",
            "dims",
        )
    return observed.astype(int)


def check_observations(ys: ArrayLike, m: int, d: int) -> np.ndarray:
    """Observed values as an (m, d) array for ``m`` phases and ``d`` observed dimensions."""
    y = as_float_array(ys, "y")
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


def check_point(y: ArrayLike, n: int, n_dims: int) -> np.ndarray:
    """An observed point, (n_dims,) broadcast to (n, n_dims), or one per phase (n, n_dims)."""
    point = as_float_array(y, "y")
    if point.shape == (n_dims,):
        return np.broadcast_to(point, (n, n_dims))
    if point.shape != (n, n_dims):
        raise InputError(
            None,
            f"has shape {point.shape}, expected ({n_dims},) or ({n}, {n_dims})",
            "y",
        )
    return point


def check_noise(cov: float | ArrayLike, m: int, d: int) -> np.ndarray:
    """Observation noise as ``(m, d, d)`` symmetric PSD matrices."""
    if isinstance(cov, float | int) and not isinstance(cov, bool) and 0.0 <= cov < np.inf:
        return np.repeat(cov * np.eye(d)[None], m, axis=0)  # the common case, fast
    r = as_float_array(cov, "cov")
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
