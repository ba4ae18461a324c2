import numpy as np
import pytest

from taskverify.geometry import (
    angular_distance,
    circular_mean,
    symmetry_period,
    wrap_angle,
    wrap_to_symmetry,
)


def test_wrap_range_and_identity():
    rng = np.random.default_rng(0)
    a = rng.uniform(-50, 50, 1000)
    w = wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-9)
    assert wrap_angle(np.pi) == pytest.approx(-np.pi)


def test_symmetry_wrapping():
    assert symmetry_period(2) == pytest.approx(np.pi)
    assert wrap_to_symmetry(np.pi / 2 + 0.1, 2) == pytest.approx(-np.pi / 2 + 0.1)
    assert wrap_to_symmetry(np.pi / 4 + 0.05, 4) == pytest.approx(-np.pi / 4 + 0.05)
    with pytest.raises(ValueError):
        symmetry_period(0)


@pytest.mark.parametrize("order", [1, 2, 4])
def test_distance_is_symmetry_aware(order):
    period = 2 * np.pi / order
    assert angular_distance(0.1, 0.1 + period, order) == pytest.approx(0.0, abs=1e-12)
    assert angular_distance(0.0, 0.3, order) == pytest.approx(0.3)
    assert angular_distance(0.0, period / 2, order) == pytest.approx(period / 2)
    rng = np.random.default_rng(order)
    d = angular_distance(rng.uniform(-9, 9, 200), rng.uniform(-9, 9, 200), order)
    assert np.all(d >= 0) and np.all(d <= period / 2 + 1e-12)


def test_circular_mean_across_the_wrap():
    assert circular_mean([np.pi - 0.1, -np.pi + 0.1]) == pytest.approx(-np.pi, abs=1e-9)
    assert circular_mean([np.pi / 2 - 0.05, -np.pi / 2 + 0.15], order=2) == pytest.approx(
        -np.pi / 2 + 0.05
    )
