"""Time ProMP ``fit`` and ``condition`` against a straightforward reference implementation.

The reference is what a direct transcription of the equations gives: basis functions built in
Python loops, the block-diagonal observation matrix materialised, explicit matrix inverses,
and the covariance update evaluated left to right as
``Sigma - ((Sigma Psi^T) (Psi Sigma Psi^T + R)^-1 Psi) Sigma``, which costs ``O(n_w^3)``
against ``O(n_w^2 d)`` for ours. Both are checked to give the same answer before timing.

Run: ``python benchmarks/bench_promp.py`` (a script, not a test; prints a table).
"""

from __future__ import annotations

import os

# Single-threaded BLAS for both implementations: on a small shared machine, BLAS threads
# spinning on tiny matrices make timings swing by 10x from run to run.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import math
import platform
import timeit
from functools import partial

import numpy as np

from taskverify.motion import ProMP

N_DEMOS, N_STEPS, N_DIMS, N_BASIS = 8, 100, 3, 20
OBSERVATION_VARIANCE = 1e-4


# ------------------------------------------------------------------------ reference


def naive_basis(z: float, centers: np.ndarray, width: float) -> list[float]:
    activations = [math.exp(-((z - c) ** 2) / (2 * width**2)) for c in centers]
    total = sum(activations)
    return [a / total for a in activations]


def naive_psi(phases: np.ndarray, n_dims: int, centers: np.ndarray, width: float) -> np.ndarray:
    """Block-diagonal observation matrix, shape (n_dims * n_steps, n_dims * n_basis)."""
    n_basis = len(centers)
    psi = np.zeros((n_dims * len(phases), n_dims * n_basis))
    for t, z in enumerate(phases):
        phi = naive_basis(z, centers, width)
        for d in range(n_dims):
            for b in range(n_basis):
                psi[d * len(phases) + t, d * n_basis + b] = phi[b]
    return psi


def naive_fit(demos, n_dims, centers, width, ridge, cov_reg):
    weights = []
    for y in demos:
        psi = naive_psi(np.linspace(0, 1, len(y)), n_dims, centers, width)
        gram_inv = np.linalg.inv(psi.T @ psi + ridge * np.eye(psi.shape[1]))
        weights.append(gram_inv @ psi.T @ y.T.ravel())
    mean = sum(weights) / len(weights)
    cov = sum(np.outer(w - mean, w - mean) for w in weights) / (len(weights) - 1)
    return mean, cov + cov_reg * np.eye(len(mean))


def naive_condition(mean, cov, phase, y, noise, n_dims, centers, width):
    psi = naive_psi(np.array([phase]), n_dims, centers, width)  # (D, n_w)
    inverse = np.linalg.inv(psi @ cov @ psi.T + noise * np.eye(n_dims))
    new_mean = mean + cov @ psi.T @ inverse @ (y - psi @ mean)
    new_cov = cov - cov @ psi.T @ inverse @ psi @ cov  # left to right: O(n_w^3)
    return new_mean, new_cov


def naive_condition_ends(mean, cov, ends, config):
    for phase, y in zip((0.0, 1.0), ends, strict=True):
        mean, cov = naive_condition(
            mean, cov, phase, y, OBSERVATION_VARIANCE, N_DIMS, config[0], config[1]
        )
    return mean, cov


# ------------------------------------------------------------------------ data


def make_demos(rng: np.random.Generator) -> list[np.ndarray]:
    t = np.linspace(0, 1, N_STEPS)[:, None]
    s = 3 * t**2 - 2 * t**3
    return [
        rng.normal([0.15, 0.0, 0.25], 0.03) * (1 - s) + np.sin(np.pi * t) * rng.normal(0, 0.01, 3)
        for _ in range(N_DEMOS)
    ]


def best_time(function, number: int) -> float:
    """Best of five repeats, seconds per call."""
    return min(timeit.repeat(function, number=number, repeat=5)) / number


def main() -> None:
    rng = np.random.default_rng(0)
    demos = make_demos(rng)
    rows = []

    for n_basis in (N_BASIS, 60):
        model = ProMP(N_DIMS, n_basis=n_basis)
        config = (model.centers, model.width, model.ridge, model.cov_reg)

        model.fit(demos)
        ref_mean, ref_cov = naive_fit(demos, N_DIMS, *config)
        assert np.allclose(model.weight_mean, ref_mean, atol=1e-8)
        assert np.allclose(model.weight_cov, ref_cov, atol=1e-10)

        y = demos[0][N_STEPS // 2] + 0.01
        ours = model.condition(0.5, y, OBSERVATION_VARIANCE)
        ref = naive_condition(
            ref_mean, ref_cov, 0.5, y, OBSERVATION_VARIANCE, N_DIMS, config[0], config[1]
        )
        assert np.allclose(ours.weight_mean, ref[0], atol=1e-9)
        assert np.allclose(ours.weight_cov, ref[1], atol=1e-10)

        ends = np.stack([demos[1][0], demos[1][-1]])
        both = model.condition_many([0.0, 1.0], ends)
        ref_both = naive_condition_ends(ref_mean, ref_cov, ends, config)
        assert np.allclose(both.weight_mean, ref_both[0], atol=1e-9)
        assert np.allclose(both.weight_cov, ref_both[1], atol=1e-10)

        label = f"{N_DEMOS} demos x {N_STEPS} steps x {N_DIMS} dims, {n_basis} basis"
        fit_ours = partial(model.fit, demos)
        fit_ref = partial(naive_fit, demos, N_DIMS, *config)
        condition_ours = partial(model.condition, 0.5, y, OBSERVATION_VARIANCE)
        condition_ref = partial(
            naive_condition, ref_mean, ref_cov, 0.5, y, OBSERVATION_VARIANCE, N_DIMS, *config[:2]
        )
        rows.append((f"fit ({label})", best_time(fit_ours, 20), best_time(fit_ref, 3)))
        rows.append(
            (
                f"condition, one 3-D point (n_w = {model.n_weights})",
                best_time(condition_ours, 200),
                best_time(condition_ref, 50),
            )
        )
        # The guidance loop's first step: start and goal at once (ours) or in turn (reference).
        rows.append(
            (
                f"condition, start + goal (n_w = {model.n_weights})",
                best_time(partial(model.condition_many, [0.0, 1.0], ends), 200),
                best_time(partial(naive_condition_ends, ref_mean, ref_cov, ends, config), 50),
            )
        )

    print(f"ProMP benchmark  (numpy {np.__version__}, python {platform.python_version()})")
    print(f"{'operation':<60} {'ours [ms]':>10} {'reference [ms]':>15} {'ratio':>7}")
    for name, fast, slow in rows:
        print(f"{name:<60} {1e3 * fast:>10.3f} {1e3 * slow:>15.3f} {slow / fast:>6.1f}x")


if __name__ == "__main__":
    main()
