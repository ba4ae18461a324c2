import math

import numpy as np
import pytest
import torch

from taskverify.models.losses import (
    angle_from_vector,
    angle_term,
    angle_term_from_vector,
    angle_vector,
    pose_loss,
    position_term,
)
from taskverify.models.regressor import decode_pose, encode_pose

T = torch.float64


def t(*v):
    return torch.tensor(v, dtype=T)


@pytest.mark.parametrize(
    ("theta_hat", "theta", "order", "expected"),
    [
        (0.3, 0.1, 1, 1 - math.cos(0.2)),  # plain difference
        (math.pi - 0.05, -math.pi + 0.05, 1, 1 - math.cos(0.1)),  # across the wrap: 0.1 apart
        (0.0, math.pi, 1, 2.0),  # opposite directions, the worst case
        (math.pi / 2 + 0.1, -math.pi / 2 + 0.1, 2, 0.0),  # half a turn apart: same for order 2
        (0.0, math.pi / 2, 2, 2.0 / 4),  # worst case of order 2, scaled by 1 / n^2
        (0.0, math.pi / 4, 4, 2.0 / 16),  # worst case of order 4
        (0.1, 0.1 + math.pi / 2, 4, 0.0),  # a quarter turn: same for order 4
    ],
)
def test_angle_term_hand_computed(theta_hat, theta, order, expected):
    got = angle_term(t(theta_hat), t(theta), order)
    assert float(got) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_angle_terms_invariant_under_symmetry_rotation(order):
    rng = np.random.default_rng(order)
    theta = torch.as_tensor(rng.uniform(-4, 4, 50), dtype=T)
    theta_hat = torch.as_tensor(rng.uniform(-4, 4, 50), dtype=T)
    vec_hat = torch.as_tensor(rng.normal(size=(50, 2)), dtype=T)
    shift = 2 * math.pi / order
    for k in (1, -1, 3):
        torch.testing.assert_close(
            angle_term(theta_hat, theta + k * shift, order), angle_term(theta_hat, theta, order)
        )
        torch.testing.assert_close(
            angle_term(theta_hat + k * shift, theta, order), angle_term(theta_hat, theta, order)
        )
        torch.testing.assert_close(
            angle_term_from_vector(vec_hat, theta + k * shift, order),
            angle_term_from_vector(vec_hat, theta, order),
        )
    # ...but not under a rotation that is not a symmetry
    assert not torch.allclose(
        angle_term(theta_hat, theta + shift / 2, order), angle_term(theta_hat, theta, order)
    )


@pytest.mark.parametrize("order", [1, 2, 4])
def test_small_errors_weigh_the_same_for_every_order(order):
    # The 1 / n^2 makes the term ~ delta^2 / 2 whatever n, so lambda means the same per class.
    delta = 1e-3
    assert float(angle_term(t(0.4 + delta), t(0.4), order)) == pytest.approx(delta**2 / 2, rel=1e-5)


def test_vector_form_equals_angle_form_on_the_circle():
    theta = t(0.2, -1.3, 2.9, 0.7)
    theta_hat = t(1.1, 2.0, -2.9, 0.7)
    orders = torch.tensor([1, 2, 3, 4])
    vec = angle_vector(theta_hat, orders)
    torch.testing.assert_close(
        angle_term_from_vector(vec, theta, orders), angle_term(theta_hat, theta, orders)
    )
    # off the circle the vector form is larger: it also pulls the norm back to 1
    assert torch.all(
        angle_term_from_vector(1.5 * vec, theta, orders) > angle_term(theta_hat, theta, orders)
    )


def test_angle_from_vector_inverts_angle_vector_modulo_the_period():
    theta = t(0.3, 2.0, -3.0)
    for order in (1, 2, 3):
        back = angle_from_vector(angle_vector(theta, order), order)
        diff = (back - theta) * order
        torch.testing.assert_close(torch.cos(diff), torch.ones(3, dtype=T))
        assert torch.all(back.abs() <= math.pi / order + 1e-12)


def test_angle_term_gradient_is_finite_at_the_wrap():
    vec = torch.tensor([[-1.0, 1e-9]], dtype=T, requires_grad=True)
    loss = angle_term_from_vector(vec, t(math.pi), 1).sum()
    loss.backward()
    assert torch.isfinite(vec.grad).all()
    assert float(loss.detach()) == pytest.approx(0.0, abs=1e-12)


def test_position_term_pixels_and_box_units():
    assert float(position_term(t(13.0, 24.0), t(10.0, 20.0))) == pytest.approx(25.0)
    assert float(position_term(t(13.0, 24.0), t(10.0, 20.0), t(10.0, 20.0))) == pytest.approx(
        0.3**2 + 0.2**2
    )


def test_pose_loss_is_eq_1_averaged_over_the_batch():
    offset_hat = t(0.1, -0.2, 0.0, 0.0).view(2, 2)
    offset = t(0.0, 0.0, 0.3, 0.4).view(2, 2)
    theta = t(0.5, 1.0)
    vec_hat = angle_vector(t(0.6, 1.0 + math.pi), 1)  # errors of 0.1 and pi rad
    loss, parts = pose_loss(offset_hat, offset, vec_hat, theta, 1, angle_weight=3.0)
    pos = ((0.1**2 + 0.2**2) + (0.3**2 + 0.4**2)) / 2
    ang = ((1 - math.cos(0.1)) + 2.0) / 2
    assert float(parts["position"]) == pytest.approx(pos)
    assert float(parts["angle"]) == pytest.approx(ang)
    assert float(loss) == pytest.approx(pos + 3.0 * ang)


def test_pose_coding_round_trip():
    boxes = t(10, 20, 50, 40, 0, 0, 8, 100).view(2, 4)
    centers = t(35, 25, -2, 60).view(2, 2)
    thetas = t(2.0, -0.4)
    orders = torch.tensor([2, 1])
    offset, vec = encode_pose(boxes, centers, thetas, orders)
    torch.testing.assert_close(offset, t(0.125, -0.25, -0.75, 0.1).view(2, 2))
    xy, theta = decode_pose(boxes, torch.cat([offset, vec], 1), orders)
    torch.testing.assert_close(xy, centers)
    # theta comes back modulo its period: 2.0 for order 2 is 2.0 - pi
    torch.testing.assert_close(theta, t(2.0 - math.pi, -0.4))
