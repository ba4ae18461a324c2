"""Peer check: our ProMP against the ``movement_primitives`` package on the same demos.

``movement_primitives.promp.ProMP`` (0.9) places ``n_weights_per_dim`` Gaussians on
``linspace(0, 1, B)`` with variance ``h = -1 / (8 B^2 ln 0.7)`` and normalises them per step;
we configure ours identically (same centres, ``width = sqrt(h)``, same ridge). Its
``_rbfs_1d_sequence`` divides the time array in place by its maximum, so every array handed to
it here is a fresh copy.
"""

from __future__ import annotations

import numpy as np
import pytest

from taskverify.motion import ProMP, rbf_basis

movement_primitives_promp = pytest.importorskip("movement_primitives.promp")

N_BASIS = 20
RIDGE = 1e-6
N_DEMOS = 8
N_STEPS = 100


def make_demos(seed: int = 0) -> list[np.ndarray]:
    """Smooth 3-D approach curves from spread-out starts to the origin."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, N_STEPS)[:, None]
    s = 3 * t**2 - 2 * t**3
    demos = []
    for _ in range(N_DEMOS):
        common = rng.normal()
        start = np.array([0.15 + 0.04 * common, rng.normal(0.0, 0.03), 0.25 + 0.03 * common])
        demos.append(start * (1.0 - s) + np.sin(np.pi * t) * rng.normal(0.0, 0.01, 3))
    return demos


def their_width(n_basis: int) -> float:
    """Standard deviation of movement_primitives' RBFs (its ``h`` is the variance)."""
    return float(np.sqrt(-1.0 / (8.0 * n_basis**2 * np.log(0.7))))


def ours(cov_reg: float = 0.0) -> ProMP:
    return ProMP(3, n_basis=N_BASIS, ridge=RIDGE, width=their_width(N_BASIS), cov_reg=cov_reg)


def theirs_ridge(demos: list[np.ndarray], t: np.ndarray):
    """Their per-demo ridge regression (``ProMP.weights``), then mean and unbiased covariance."""
    peer = movement_primitives_promp.ProMP(3, n_weights_per_dim=N_BASIS)
    weights = np.array([peer.weights(t.copy(), y, lmbda=RIDGE) for y in demos])
    return peer.from_weight_distribution(weights.mean(axis=0), np.cov(weights, rowvar=False))


@pytest.fixture(scope="module")
def grid() -> np.ndarray:
    return np.linspace(0.0, 1.0, N_STEPS)


@pytest.mark.parametrize("seed", [0, 1])
def test_ridge_regression_path_matches(grid, seed):
    demos = make_demos(seed)
    peer = theirs_ridge(demos, grid)
    model = ours().fit(demos)
    # Same estimator, same basis, same ridge: the only difference is their pinv against our
    # Cholesky solve of Phi^T Phi + ridge I (condition number ~1e5 here), i.e. round-off far
    # below 1e-10 on trajectories of ~0.3 m (observed ~1e-16).
    np.testing.assert_allclose(model.mean(grid), peer.mean_trajectory(grid.copy()), atol=1e-10)
    np.testing.assert_allclose(
        model.std(grid), np.sqrt(peer.var_trajectory(grid.copy())), atol=1e-10
    )
    np.testing.assert_allclose(model.weight_mean, peer.weight_mean, atol=1e-8)


def test_regulariser_adds_the_documented_variance(grid):
    demos = make_demos()
    peer = theirs_ridge(demos, grid)
    model = ours(cov_reg=1e-6).fit(demos)
    # cov_reg on the weight diagonal adds cov_reg * |phi(z)|^2 to each dimension's variance.
    phi = rbf_basis(grid, model.centers, model.width)
    extra = 1e-6 * (phi**2).sum(axis=1)[:, None]
    np.testing.assert_allclose(
        model.std(grid) ** 2, peer.var_trajectory(grid.copy()) + extra, rtol=0, atol=1e-14
    )


def test_conditioning_matches(grid):
    demos = make_demos()
    peer = theirs_ridge(demos, grid)
    model = ours().fit(demos)
    y, noise = np.array([0.1, 0.02, 0.15]), 1e-4 * np.eye(3)
    peer_post = peer.condition_position(y, y_cov=noise, t=0.5)
    post = model.condition(0.5, y, noise)
    # Their explicit inverse of a well-conditioned 3 x 3 against our Cholesky solve.
    np.testing.assert_allclose(post.mean(grid), peer_post.mean_trajectory(grid.copy()), atol=1e-10)
    np.testing.assert_allclose(
        post.std(grid), np.sqrt(peer_post.var_trajectory(grid.copy())), atol=1e-9
    )
    # Several via-points: theirs one after another (their `via_points` helper only takes 1-D
    # via-points), ours all at once.
    phases = np.array([0.0, 0.5, 1.0])
    ys = np.array([[0.2, 0.0, 0.3], [0.1, 0.02, 0.15], [0.0, 0.0, 0.0]])
    peer_via = peer
    for z, y_i in zip(phases, ys, strict=True):
        peer_via = peer_via.condition_position(y_i, y_cov=noise, t=z)
    via = model.condition_many(phases, ys, noise)
    np.testing.assert_allclose(via.mean(grid), peer_via.mean_trajectory(grid.copy()), atol=1e-10)
    np.testing.assert_allclose(
        via.std(grid), np.sqrt(peer_via.var_trajectory(grid.copy())), atol=1e-9
    )


def test_em_imitation_path_agrees_within_the_basis_residual(grid):
    demos = make_demos()
    peer = movement_primitives_promp.ProMP(3, n_weights_per_dim=N_BASIS)
    peer.imitate([grid.copy() for _ in demos], demos)
    model = ours().fit(demos)
    # `imitate` is not ridge regression: it is the EM of Lazaric & Ghavamzadeh with a
    # first-order (gamma = 0.7) differenced noise model, so each demo's weights are a
    # least-squares projection in a different metric, and its weight covariance divides by
    # M instead of M - 1. Two projections of the same demo onto the same basis differ by about
    # the part of the demo the basis cannot represent, so the tolerance is the largest
    # per-demo fitting residual of our own fit (~2e-4 m here; observed differences ~7e-5 m,
    # against trajectories of ~0.3 m and standard deviations up to ~0.03 m).
    residual = max(
        np.abs(ours().fit([y]).mean(grid) - y).max()
        for y in demos  # a one-demo fit's mean is that demo's reconstruction
    )
    assert 0 < residual < 1e-3
    np.testing.assert_allclose(model.mean(grid), peer.mean_trajectory(grid.copy()), atol=residual)
    unbiased = np.sqrt(peer.var_trajectory(grid.copy()) * N_DEMOS / (N_DEMOS - 1))
    np.testing.assert_allclose(model.std(grid), unbiased, atol=residual)
