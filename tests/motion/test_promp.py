"""Tests of the ProMP: learning, conditioning, sampling, phase estimation, persistence."""

from __future__ import annotations

import os

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from taskverify.errors import InputError
from taskverify.motion import OBSERVATION_VARIANCE, ProMP, rbf_basis, time_to_phase

N_BASIS = 12


def make_demos(seed: int = 0, n_demos: int = 6, n_steps: int = 60) -> list[np.ndarray]:
    """Smooth 3-D approach curves from spread-out starts to a goal at the origin.

    x and z of the start share a common random factor, so the learned distribution couples
    them (positive cross-covariance); y varies on its own.
    """
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n_steps)[:, None]
    s = 3 * t**2 - 2 * t**3  # smooth step 0 -> 1
    demos = []
    for _ in range(n_demos):
        common = rng.normal()
        start = np.array([0.15 + 0.04 * common, rng.normal(0.0, 0.03), 0.25 + 0.03 * common])
        bump = np.sin(np.pi * t) * rng.normal(0.0, 0.01, 3)
        demos.append(start * (1.0 - s) + bump)
    return demos


@pytest.fixture(scope="module")
def demos() -> list[np.ndarray]:
    return make_demos()


@pytest.fixture(scope="module")
def promp(demos) -> ProMP:
    return ProMP(3, n_basis=N_BASIS).fit(demos)


def independent_basis(z: float, centers: np.ndarray, width: float) -> np.ndarray:
    """Normalised RBFs written out directly, for closed-form checks."""
    b = np.array([np.exp(-((z - c) ** 2) / (2 * width**2)) for c in centers])
    return b / b.sum()


def observation_matrix(z: float, promp: ProMP) -> np.ndarray:
    """Psi(z) = kron(I_D, phi(z)), shape (D, D * B): the documented block-per-dimension layout."""
    phi = independent_basis(z, promp.centers, promp.width)
    return np.kron(np.eye(promp.n_dims), phi[None, :])


def assert_symmetric_psd(matrix: np.ndarray, rel_tol: float = 1e-12) -> None:
    np.testing.assert_array_equal(matrix, matrix.T)
    eigenvalues = np.linalg.eigvalsh(matrix)
    assert eigenvalues.min() >= -rel_tol * max(eigenvalues.max(), 1e-300), eigenvalues.min()


# ------------------------------------------------------------------------------ learning


def test_fit_recovers_mean_and_unbiased_cov_of_exactly_representable_demos():
    rng = np.random.default_rng(1)
    model = ProMP(2, n_basis=8, ridge=0.0, cov_reg=0.0)
    z = np.linspace(0, 1, 40)
    weights = rng.normal(size=(5, model.n_weights))
    phi = np.stack([independent_basis(zi, model.centers, model.width) for zi in z])
    demos = [phi @ w.reshape(2, 8).T for w in weights]  # block per dimension
    model.fit(demos)
    np.testing.assert_allclose(model.weight_mean, weights.mean(axis=0), atol=1e-9)
    np.testing.assert_allclose(model.weight_cov, np.cov(weights, rowvar=False), atol=1e-9)
    assert model.n_demos == 5


def test_cov_reg_is_added_to_the_diagonal(demos):
    plain = ProMP(3, n_basis=N_BASIS, cov_reg=0.0).fit(demos)
    regularised = ProMP(3, n_basis=N_BASIS, cov_reg=1e-3).fit(demos)
    np.testing.assert_allclose(
        regularised.weight_cov - plain.weight_cov, 1e-3 * np.eye(plain.n_weights), atol=1e-15
    )
    # Fewer demos than weights: the plain sample covariance is rank-deficient.
    assert np.linalg.matrix_rank(plain.weight_cov) <= len(demos) - 1


def test_mean_and_std_follow_the_demonstrations(promp, demos):
    z = np.linspace(0, 1, 60)
    stacked = np.stack(demos)
    np.testing.assert_allclose(promp.mean(z), stacked.mean(axis=0), atol=2e-3)
    np.testing.assert_allclose(promp.std(z), stacked.std(axis=0, ddof=1), atol=2e-3)


def test_fit_accepts_per_demo_phases_of_different_lengths():
    long, short = make_demos(n_demos=2, n_steps=80)[0], make_demos(seed=3, n_steps=30)[0]
    z_long, z_short = np.linspace(0, 1, 80), np.linspace(0, 1, 30)
    model = ProMP(3, n_basis=N_BASIS).fit([long, short], phases=[z_long, z_short])
    reference = ProMP(3, n_basis=N_BASIS).fit([long, short])
    np.testing.assert_allclose(model.weight_mean, reference.weight_mean, atol=1e-12)
    assert model.fit([long]) is model  # fit returns self


def test_mean_velocity_is_the_derivative_and_scales_with_duration(promp):
    z = np.linspace(0.05, 0.95, 7)
    h = 1e-6
    numeric = (promp.mean(z + h) - promp.mean(z - h)) / (2 * h)
    np.testing.assert_allclose(promp.mean_velocity(z), numeric, atol=1e-6)
    np.testing.assert_allclose(promp.mean_velocity(z, duration=4.0), numeric / 4.0, atol=1e-6)


def test_time_to_phase_divides_by_duration_without_mutating():
    times = np.array([0.0, 1.0, 2.0])
    np.testing.assert_allclose(time_to_phase(times, 2.0), [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(times, [0.0, 1.0, 2.0])
    with pytest.raises(InputError, match="duration"):
        time_to_phase(times, 0.0)


# ------------------------------------------------------------------------------ conditioning


def test_condition_matches_the_closed_form_gaussian_posterior(promp):
    z_obs, y_obs = 0.3, np.array([0.2, 0.05, 0.1])
    noise = np.diag([1e-4, 4e-4, 2e-4])
    conditioned = promp.condition(z_obs, y_obs, np.diag(noise))

    mu, sigma = np.array(promp.weight_mean), np.array(promp.weight_cov)
    h = observation_matrix(z_obs, promp)
    gain = sigma @ h.T @ np.linalg.inv(h @ sigma @ h.T + noise)
    mu_post = mu + gain @ (y_obs - h @ mu)
    sigma_post = sigma - gain @ h @ sigma

    np.testing.assert_allclose(conditioned.weight_mean, mu_post, atol=1e-12)
    np.testing.assert_allclose(conditioned.weight_cov, sigma_post, atol=1e-12)
    np.testing.assert_allclose(conditioned.mean(z_obs)[0], h @ mu_post, atol=1e-12)
    # The same posterior in trajectory space, at another phase: m + C_za (C_aa + R)^-1 (y - m_a).
    h_other = observation_matrix(0.7, promp)
    c_cross, c_obs = h_other @ sigma @ h.T, h @ sigma @ h.T
    expected = h_other @ mu + c_cross @ np.linalg.solve(c_obs + noise, y_obs - h @ mu)
    np.testing.assert_allclose(conditioned.mean(0.7)[0], expected, atol=1e-12)
    # A new object; the prior is untouched.
    assert conditioned is not promp
    np.testing.assert_array_equal(promp.weight_mean, mu)


@pytest.mark.parametrize("cov_reg", [1e-6, 0.0])
def test_tiny_noise_meets_three_3d_via_points(demos, cov_reg):
    model = ProMP(3, n_basis=N_BASIS, cov_reg=cov_reg).fit(demos[:3])  # 3 demos, 36 weights
    phases = np.array([0.2, 0.55, 0.9])
    # Off the demonstrated subspace: each via-point moves a different dimension.
    via = model.mean(phases) + np.array(
        [[0.05, -0.04, 0.0], [0.0, 0.06, -0.05], [-0.03, 0.0, 0.04]]
    )
    conditioned = model.condition_many(phases, via, 1e-12)
    error = np.abs(conditioned.mean(phases) - via).max()
    if cov_reg > 0:
        assert error < 1e-4
    else:
        # Rank-deficient covariance (3 demos < 36 weights): the via-points are missed.
        assert error > 1e-3


def via_points(promp: ProMP, seed: int = 4, m: int = 4) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    phases = np.sort(rng.uniform(0, 1, m))
    return phases, promp.mean(phases) + rng.normal(0, 0.02, (m, 3))


@pytest.mark.parametrize(
    "noise",
    [
        OBSERVATION_VARIANCE,
        np.array([1e-4, 3e-4, 2e-4]),
        np.array([[2e-4, 5e-5, 0], [5e-5, 1e-4, 0], [0, 0, 3e-4]]),
    ],
    ids=["scalar", "per-dim", "full"],
)
def test_sequential_batch_and_permuted_conditioning_agree(promp, noise):
    phases, ys = via_points(promp)
    batch = promp.condition_many(phases, ys, noise)
    also_batch = promp.condition(phases, ys, noise)  # condition accepts arrays too
    sequential = promp
    for z, y in zip(phases, ys, strict=True):
        sequential = sequential.condition(z, y, noise)
    permuted = promp
    for j in [2, 0, 3, 1]:
        permuted = permuted.condition(phases[j], ys[j], noise)
    shuffled = promp.condition_many(phases[[3, 1, 0, 2]], ys[[3, 1, 0, 2]], noise)
    for other in (also_batch, sequential, permuted, shuffled):
        np.testing.assert_allclose(other.weight_mean, batch.weight_mean, rtol=0, atol=1e-10)
        np.testing.assert_allclose(other.weight_cov, batch.weight_cov, rtol=0, atol=1e-10)


def test_per_observation_covariances(promp):
    phases, ys = via_points(promp, m=2)
    covs = np.stack([1e-4 * np.eye(3), 9e-4 * np.eye(3)])
    batch = promp.condition_many(phases, ys, covs)
    sequential = promp.condition(phases[0], ys[0], 1e-4).condition(phases[1], ys[1], 9e-4)
    np.testing.assert_allclose(batch.weight_mean, sequential.weight_mean, atol=1e-10)


@pytest.mark.parametrize("noise", [OBSERVATION_VARIANCE, 1e-8])
def test_covariance_stays_symmetric_psd_after_50_conditionings(promp, noise):
    rng = np.random.default_rng(5)
    model = promp
    for _ in range(50):
        z = rng.uniform(0, 1)
        model = model.condition(z, model.mean(z)[0] + rng.normal(0, 0.01, 3), noise)
    assert_symmetric_psd(np.asarray(model.weight_cov))
    for c in model.cov(np.linspace(0, 1, 21)):
        assert_symmetric_psd(c)
    assert np.all(np.isfinite(model.weight_mean))


def test_partial_dimension_conditioning_moves_the_others_through_cross_covariance(promp):
    z, x_obs = 0.0, 0.25  # observe x only, well above the mean start
    conditioned = promp.condition(z, [x_obs], 1e-4, dims=[0])
    prior_mean, prior_cov = promp.mean(z)[0], promp.cov(z)[0]
    # Trajectory-space closed form for one observed dimension.
    shift = prior_cov[:, 0] / (prior_cov[0, 0] + 1e-4) * (x_obs - prior_mean[0])
    np.testing.assert_allclose(conditioned.mean(z)[0], prior_mean + shift, atol=1e-10)
    # The demos couple x and z (common start factor): z rises with x, by a clear margin.
    assert prior_cov[0, 2] > 0
    assert conditioned.mean(z)[0, 2] - prior_mean[2] > 0.5 * (x_obs - prior_mean[0])
    # Observing all dimensions restricted to dims=[0, 1, 2] is the same as dims=None.
    full = promp.condition(z, [0.2, 0.0, 0.3], 1e-4)
    explicit = promp.condition(z, [0.2, 0.0, 0.3], 1e-4, dims=[0, 1, 2])
    np.testing.assert_allclose(full.weight_mean, explicit.weight_mean, atol=1e-14)


def test_partial_dims_in_shuffled_order(promp):
    a = promp.condition(0.4, [0.1, 0.2], [1e-4, 2e-4], dims=[2, 0])
    b = promp.condition(0.4, [0.2, 0.1], [2e-4, 1e-4], dims=[0, 2])
    np.testing.assert_allclose(a.weight_mean, b.weight_mean, atol=1e-12)


# ------------------------------------------------------------------------------ sampling


def test_samples_reproduce_the_analytic_mean_and_variance(promp):
    n = 20000
    z = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    samples = promp.sample(z, n, rng=np.random.default_rng(6))
    assert samples.shape == (n, 5, 3)
    mean, var = promp.mean(z), promp.std(z) ** 2
    # Monte-Carlo bounds at 5 standard errors (a false alarm has probability < 1e-5 per entry):
    # the sample mean has standard error sqrt(var / n); the sample variance of a Gaussian has
    # standard error var * sqrt(2 / (n - 1)).
    assert np.all(np.abs(samples.mean(axis=0) - mean) < 5 * np.sqrt(var / n))
    assert np.all(np.abs(samples.var(axis=0, ddof=1) - var) < 5 * var * np.sqrt(2 / (n - 1)))
    # Cross-covariance too (x-z at phase 0), within a loose 10 % of the scale.
    c = promp.cov(z)[0]
    sample_c = np.cov(samples[:, 0, :], rowvar=False)
    assert abs(sample_c[0, 2] - c[0, 2]) < 0.1 * np.sqrt(c[0, 0] * c[2, 2])


def test_sampling_is_seeded(promp):
    a = promp.sample([0.1, 0.9], 3, rng=7)
    b = promp.sample([0.1, 0.9], 3, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, promp.sample([0.1, 0.9], 3, rng=8))


# ------------------------------------------------------------------------------ phase


@pytest.mark.parametrize("conditioned", [False, True])
def test_estimate_phase_recovers_points_on_the_mean(promp, demos, conditioned):
    model = promp
    if conditioned:  # as the guidance loop does: start and goal at k = 0
        model = promp.condition_many([0.0, 1.0], [demos[0][0], demos[0][-1]])
    for z in [0.03, 0.1, 0.25, 0.5, 0.62, 0.8, 0.95]:
        assert model.estimate_phase(model.mean(z)[0]) == pytest.approx(z, abs=1e-4)


def test_log_likelihood_is_the_gaussian_log_density(promp):
    y = np.array([0.1, 0.0, 0.2])
    for z in [0.0, 0.4, 1.0]:
        expected = multivariate_normal(promp.mean(z)[0], promp.cov(z)[0] + 1e-4 * np.eye(3)).logpdf(
            y
        )
        assert promp.log_likelihood(z, y) == pytest.approx(expected, rel=1e-10)
    grid = np.linspace(0, 1, 5)
    np.testing.assert_allclose(
        promp.log_likelihood(grid, y), [promp.log_likelihood(z, y) for z in grid], rtol=1e-12
    )


def test_likelihood_criterion_finds_the_maximum_of_log_likelihood(promp):
    y = promp.mean(0.4)[0] + np.array([0.01, -0.005, 0.0])
    dense = np.linspace(0, 1, 4001)
    best = dense[np.argmax(promp.log_likelihood(dense, y))]
    assert promp.estimate_phase(y, criterion="likelihood") == pytest.approx(best, abs=5e-4)
    assert promp.estimate_phase(y, grid=np.linspace(0, 1, 11), criterion="likelihood") == (
        pytest.approx(best, abs=5e-4)
    )


# ------------------------------------------------------------------------------ conventions


def test_single_phase_queries_equal_the_grid_entry(promp):
    grid = np.linspace(0, 1, 11)
    y = np.array([0.1, 0.0, 0.1])
    for i in [0, 5, 10]:
        for single in (grid[i], [grid[i]], np.array([grid[i]]), float(grid[i])):
            np.testing.assert_allclose(promp.mean(single)[0], promp.mean(grid)[i], atol=1e-15)
            np.testing.assert_allclose(promp.cov(single)[0], promp.cov(grid)[i], atol=1e-15)
            np.testing.assert_allclose(promp.std(single)[0], promp.std(grid)[i], atol=1e-15)
            np.testing.assert_allclose(
                promp.mean_velocity(single)[0], promp.mean_velocity(grid)[i], atol=1e-12
            )
            assert promp.log_likelihood(single, y) == pytest.approx(
                promp.log_likelihood(grid, y)[i], rel=1e-12
            )
    # Not normalised by its own maximum: the middle is not the end.
    assert np.abs(promp.mean([0.5]) - promp.mean([1.0])).max() > 0.05


def test_basis_is_normalised_per_phase_even_for_narrow_widths():
    # Far from every centre each exponential underflows; normalising each phase after
    # subtracting its own largest exponent keeps every row finite and summing to one.
    centers = np.linspace(0, 1, 5)
    grid = np.linspace(0, 1, 101)
    phi = rbf_basis(grid, centers, 0.002)
    assert np.all(np.isfinite(phi))
    np.testing.assert_allclose(phi.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(rbf_basis([grid[37]], centers, 0.002)[0], phi[37], atol=1e-15)


def test_default_observation_variance_is_the_papers(promp):
    assert OBSERVATION_VARIANCE == 1e-4
    y = [0.2, 0.0, 0.1]
    np.testing.assert_allclose(
        promp.condition(0.5, y).weight_mean, promp.condition(0.5, y, 1e-4).weight_mean
    )


def test_inputs_are_not_mutated(demos):
    originals = [d.copy() for d in demos]
    phases = [np.linspace(0, 1, len(d)) for d in demos]
    phases_copy = [p.copy() for p in phases]
    model = ProMP(3, n_basis=N_BASIS).fit(demos, phases)
    query = np.array([0.0, 0.3, 0.6])
    query_copy = query.copy()
    y, noise = np.array([0.2, 0.0, 0.1]), np.array([1e-4, 1e-4, 2e-4])
    conditioned = model.condition(0.3, y, noise)
    model.mean(query), model.cov(query), model.sample(query, 2, rng=0)
    model.estimate_phase(y), model.log_likelihood(query, y)
    for a, b in zip(demos + phases, originals + phases_copy, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(query, query_copy)
    np.testing.assert_array_equal(y, [0.2, 0.0, 0.1])
    np.testing.assert_array_equal(noise, [1e-4, 1e-4, 2e-4])
    assert not np.array_equal(conditioned.weight_mean, model.weight_mean)
    with pytest.raises(ValueError):  # exposed weights are read-only
        model.weight_mean[0] = 1.0


def test_integer_float32_and_list_inputs_are_accepted():
    demos_mm = [np.round(1000 * d).astype(np.int64) for d in make_demos()]  # integer millimetres
    as_float = ProMP(3, n_basis=N_BASIS).fit([d.astype(float) for d in demos_mm])
    as_int = ProMP(3, n_basis=N_BASIS).fit(demos_mm)
    as_list = ProMP(3, n_basis=N_BASIS).fit([d.tolist() for d in demos_mm])
    np.testing.assert_allclose(as_int.weight_mean, as_float.weight_mean, atol=1e-9)
    np.testing.assert_allclose(as_list.weight_cov, as_float.weight_cov, atol=1e-9)
    # Integer phases and observations, float32 phases.
    np.testing.assert_allclose(as_int.mean(np.array([0, 1])), as_float.mean([0.0, 1.0]))
    np.testing.assert_allclose(
        as_int.mean(np.array([0.5], dtype=np.float32)), as_float.mean(0.5), atol=1e-9
    )
    a = as_int.condition(np.int64(1), np.array([0, 0, 0]), 1)
    b = as_float.condition(1.0, np.zeros(3), 1.0)
    np.testing.assert_allclose(a.weight_mean, b.weight_mean, atol=1e-9)


# ------------------------------------------------------------------------------ validation


def test_wrong_trajectory_shape_names_the_demo_and_the_shapes(demos):
    bad = [demos[0], demos[1], np.zeros((10, 2))]
    with pytest.raises(InputError, match=r"trajectory 2 has shape \(10, 2\), expected \(T, 3\)"):
        ProMP(3).fit(bad)


@pytest.mark.parametrize(
    ("call", "pattern"),
    [
        (lambda p: p.mean([0.5, 1.5]), r"phases.*\[0, 1\].*1\.5"),
        (lambda p: p.mean(np.ones((2, 2))), r"shape \(2, 2\)"),
        (lambda p: p.mean([np.nan]), "non-finite"),
        (lambda p: p.mean(["a"]), "real numbers"),
        (lambda p: p.condition(0.5, [1.0, 2.0]), r"shape \(2,\), expected \(1, 3\)"),
        (lambda p: p.condition(0.5, [1.0, 2.0, 3.0], np.ones(2)), r"cov.*shape \(2,\)"),
        (lambda p: p.condition(0.5, [1.0, 2.0, 3.0], -1.0), "positive semi-definite"),
        (lambda p: p.condition(0.5, [1.0], dims=[3]), "dims"),
        (lambda p: p.estimate_phase([0.0, 0.0]), r"shape \(2,\)"),
        (lambda p: p.estimate_phase([0.0, 0.0, 0.0], criterion="max"), "criterion"),
    ],
)
def test_bad_arguments_raise_clear_input_errors(promp, call, pattern):
    with pytest.raises(InputError, match=pattern):
        call(promp)


def test_unfitted_model_says_so():
    with pytest.raises(RuntimeError, match="fit"):
        ProMP(2).mean(0.5)


def test_phases_must_match_trajectory_length(demos):
    with pytest.raises(InputError, match=r"phases\[1\].*59 phases for a trajectory of 60"):
        ProMP(3).fit(demos[:2], [np.linspace(0, 1, 60), np.linspace(0, 1, 59)])


# ------------------------------------------------------------------------------ persistence


def test_save_load_round_trip(promp, tmp_path):
    conditioned = promp.condition(0.0, [0.2, 0.0, 0.3])
    path = tmp_path / "insertion.promp.npz"
    conditioned.save(path)
    loaded = ProMP.load(path)
    np.testing.assert_array_equal(loaded.weight_mean, conditioned.weight_mean)
    np.testing.assert_array_equal(loaded.weight_cov, conditioned.weight_cov)
    np.testing.assert_array_equal(loaded.centers, conditioned.centers)
    assert (loaded.width, loaded.ridge, loaded.cov_reg, loaded.n_demos) == (
        conditioned.width,
        conditioned.ridge,
        conditioned.cov_reg,
        conditioned.n_demos,
    )
    z = np.linspace(0, 1, 9)
    np.testing.assert_array_equal(loaded.mean(z), conditioned.mean(z))
    assert os.listdir(tmp_path) == ["insertion.promp.npz"]  # no temporary file left behind


def _rewrite(path, **changes):
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        ({"weight_cov": None}, "weight_cov: missing key"),
        ({"weight_mean": np.zeros(5)}, r"weight_mean: has shape \(5,\), expected \(36,\)"),
        ({"weight_mean": np.full(36, np.nan)}, "weight_mean: has non-finite values"),
        ({"centers": np.zeros(3)}, r"centers: has shape \(3,\)"),
        ({"format": np.array("something else")}, "format"),
        ({"width": np.array(-1.0)}, "width"),
        ({"weight_cov": -np.eye(36)}, "weight_cov: is not positive semi-definite"),
    ],
)
def test_load_rejects_corrupt_files_naming_file_and_key(promp, tmp_path, changes, pattern):
    path = tmp_path / "model.npz"
    promp.save(path)
    _rewrite(path, **changes)
    with pytest.raises(InputError, match=pattern) as info:
        ProMP.load(path)
    assert str(path) in str(info.value)


def test_load_rejects_a_file_that_is_not_npz(tmp_path):
    path = tmp_path / "garbage.npz"
    path.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(InputError, match=r"garbage\.npz"):
        ProMP.load(path)
    with pytest.raises(InputError, match="no such file"):
        ProMP.load(tmp_path / "missing.npz")


def test_exact_observation_of_a_rank_deficient_model_is_refused(demos):
    model = ProMP(3, n_basis=N_BASIS, cov_reg=0.0).fit(demos[:1])  # one demo: zero covariance
    with pytest.raises(InputError, match="singular"):
        model.condition(0.5, [0.1, 0.0, 0.1], 0.0)
    with pytest.raises(InputError, match="singular"):
        model.log_likelihood(0.5, [0.1, 0.0, 0.1], 0.0)
    # With observation noise it is well defined: the mean stays the demo's.
    kept = model.condition(0.5, [0.1, 0.0, 0.1], 1e-4)
    np.testing.assert_allclose(kept.weight_mean, model.weight_mean)
