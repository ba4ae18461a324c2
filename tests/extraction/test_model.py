"""The one-view appearance model, its axis and masks; GrabCut masks from a box."""

import math

import numpy as np
import pytest

from taskverify.errors import InputError
from taskverify.extraction import learn_model, mask_from_box, principal_axis
from taskverify.extraction.model import edge_axis, edge_mask
from taskverify.geometry.angles import angular_distance

from .synthetic import ASYMMETRIC, RECTANGLE, background, draw_part, scene


def _ellipse(angle, size=(120, 160), axes=(40, 12)):
    import cv2

    m = np.zeros(size, np.uint8)
    cv2.ellipse(m, (80, 60), axes, math.degrees(angle), 0, 360, 1, -1)
    return m.astype(bool)


@pytest.mark.parametrize("angle", [-1.2, 0.0, 0.4, 1.5])
def test_principal_axis_of_an_ellipse(angle):
    c, th = principal_axis(_ellipse(angle), order=2)
    assert np.allclose(c, [80, 60], atol=0.2)
    assert angular_distance(th, angle, 2) < 0.02
    assert -np.pi / 2 <= th < np.pi / 2


def test_order_one_axis_points_along_the_skew():
    # a wedge: wide at -x, a long thin tail toward +x (skewness > 0 along +x)
    img = np.zeros((120, 200, 3), np.uint8)
    poly = np.array([[-30, -20], [-10, -20], [60, -3], [60, 3], [-10, 20], [-30, 20]], float)
    for angle in (0.3, 2.5, -2.0):
        m = draw_part(img.copy(), poly, (100, 60, angle, 1.0), patch=False)
        _, th = principal_axis(m, order=1)
        assert angular_distance(th, angle, 1) < 0.05


def test_edge_axis_corrects_a_skewed_axis():
    tangent = np.full(40, 0.3)  # edges running at 0.3 rad (gradient angles at 0.3 + pi/2)
    noise = 0.3 + np.pi / 2 + np.array([1.2, -1.3, 1.5])  # and a few across it
    angles = np.concatenate([tangent + np.pi / 2, noise])
    assert abs(edge_axis(0.45, angles) - 0.3) < 1e-9
    assert edge_axis(1.2, angles) == 1.2  # nothing near: unchanged


def test_model_axis_and_budgets():
    rng = np.random.default_rng(0)
    img, mask = scene(rng, RECTANGLE, (200, 160, 0.5, 1.0), patch=False)
    model = learn_model(img, mask, symmetry_order=2)
    assert angular_distance(model.theta0, 0.5, 2) < 0.02
    assert len(model.edge_xy) == 120 and len(model.color_xy) == 60
    assert len(model.hough_index) == 48
    assert np.allclose(model.center, np.argwhere(mask)[:, ::-1].mean(axis=0))
    assert model.radius == pytest.approx(math.hypot(36, 14), abs=2.5)


def test_warped_and_edge_masks_follow_the_pose():
    rng = np.random.default_rng(1)
    pose0 = (150, 140, 0.0, 1.0)
    img, mask = scene(rng, ASYMMETRIC, pose0)
    model = learn_model(img, mask)
    c = model.center
    same = model.warped_mask(np.array([c[0], c[1], 0, 1, 0, 0]), (400, 320))
    assert (same & mask).sum() / (same | mask).sum() > 0.97
    moved_pose = np.array([c[0] + 60, c[1] + 30, 1.0, 1.2, 0, 0])
    _, truth = scene(rng, ASYMMETRIC, (pose0[0] + 60, pose0[1] + 30, 1.0, 1.2))
    # the part is drawn about its polygon origin, the model about its centroid: move the
    # drawn one to the same centre
    moved = model.warped_mask(moved_pose, (400, 320))
    area = moved.sum() / mask.sum()
    assert area == pytest.approx(1.44, rel=0.05)
    e = edge_mask(model, np.array([c[0], c[1], 0, 1, 0, 0]), (400, 320))
    border = mask & ~np.roll(mask, 1, axis=1)
    assert e[border].mean() > 0.9 and e[~mask].mean() < 0.2
    assert truth.any()


def test_mask_from_box_finds_the_part():
    rng = np.random.default_rng(2)
    img = background(rng, clutter=0)
    truth = draw_part(img, ASYMMETRIC, (200, 160, 0.2, 1.3))
    ys, xs = np.nonzero(truth)
    box = (xs.min() - 8, ys.min() - 8, xs.max() + 8, ys.max() + 8)
    got = mask_from_box(img, box)
    iou = (got & truth).sum() / (got | truth).sum()
    assert iou > 0.85
    with pytest.raises(InputError, match="too small"):
        mask_from_box(img, (10, 10, 12, 40))
    with pytest.raises(InputError, match="xyxy"):
        mask_from_box(img, (50, 50, 10, 10))


def test_a_given_centre_and_axis_are_the_labelled_ones():
    rng = np.random.default_rng(4)
    img, mask = scene(rng, RECTANGLE, (200, 160, 0.0, 1.0), patch=False)
    model = learn_model(img, mask, symmetry_order=2, center=(190.0, 158.0), theta0=0.2)
    assert np.allclose(model.center, [190.0, 158.0]) and model.theta0 == pytest.approx(0.2)
    est_pose = np.array([190.0, 158.0, 0.0, 1.0, 0.0, 0.0])
    from taskverify.extraction import compute_features, score_poses

    assert score_poses(model, compute_features(img), est_pose[None])[0] > 0.99
    with pytest.raises(InputError):
        learn_model(img, mask, center=(np.nan, 1.0))
