"""Pose recovery on synthetic images where the true transform is known."""

import math

import numpy as np
import pytest

from taskverify.errors import InputError
from taskverify.extraction import compute_features, estimate_pose, learn_model
from taskverify.extraction.annealing import systematic_resample
from taskverify.extraction.hough import _pairings_in_range
from taskverify.extraction.pose import SearchParams
from taskverify.extraction.scoring import TWO_PI, score_poses
from taskverify.geometry.angles import angular_distance

from .synthetic import ASYMMETRIC, RECTANGLE, background, scene, transform

MODEL_POSE = (200.0, 160.0, 0.0, 1.0)


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(11)
    img, mask = scene(rng, ASYMMETRIC, MODEL_POSE)
    return learn_model(img, mask, symmetry_order=1)


def true_center(model, pose):
    rel = model.center - np.array(MODEL_POSE[:2])
    return transform(rel[None], pose)[0]


CASES = [  # (rotation, scale, occlusion): the full circle, scales 0.7-1.4, 30 % covered
    (-3.0, 0.7, 0.0),
    (-2.2, 1.4, 0.3),
    (-1.3, 1.0, 0.0),
    (-0.4, 0.85, 0.3),
    (0.5, 1.2, 0.0),
    (1.4, 0.75, 0.3),
    (2.3, 1.3, 0.0),
    (3.1, 1.05, 0.3),
]


@pytest.mark.parametrize(("angle", "scale", "occlusion"), CASES)
def test_pose_is_recovered(model, angle, scale, occlusion):
    rng = np.random.default_rng(int(1000 * (angle + 4)))
    x, y = rng.uniform(110, 290), rng.uniform(100, 220)
    pose = (x, y, angle, scale)
    img, _ = scene(rng, ASYMMETRIC, pose, occlusion=occlusion)
    est = estimate_pose(model, compute_features(img), rng=np.random.default_rng(0))
    assert not est.lost
    # a cover over 30 % of the part hides the edges that fix its length: looser there
    assert np.hypot(*(est.pose[:2] - true_center(model, pose))) < (2.0 if occlusion else 1.0)
    assert angular_distance(est.pose[2], angle) < 0.03
    # theta is the model-view axis carried along: theta0 + rotation, wrapped (order 1)
    assert angular_distance(est.theta, model.theta0 + angle) < 0.03
    assert abs(math.log(est.scale / scale)) < (0.05 if occlusion else 0.02)
    assert est.score > (0.6 if occlusion else 0.85)
    cov = est.covariance
    assert cov.shape == (6, 6) and np.all(np.linalg.eigvalsh(cov) > 0)
    assert np.sqrt(cov[0, 0]) < 2.0  # a confident estimate is a tight one


def test_occlusion_lowers_the_score_but_not_the_accuracy(model):
    rng = np.random.default_rng(5)
    pose = (180.0, 150.0, 0.8, 1.1)
    clean, _ = scene(np.random.default_rng(5), ASYMMETRIC, pose)
    covered, _ = scene(np.random.default_rng(5), ASYMMETRIC, pose, occlusion=0.3)
    a = estimate_pose(model, compute_features(clean), rng=rng)
    b = estimate_pose(model, compute_features(covered), rng=rng)
    assert b.score < a.score - 0.1
    assert np.hypot(*(a.pose[:2] - b.pose[:2])) < 1.5


def test_symmetric_part_gives_both_symmetric_modes():
    rng = np.random.default_rng(3)
    img0, m0 = scene(rng, RECTANGLE, (200, 160, 0.3, 1.0), patch=False)
    model = learn_model(img0, m0, symmetry_order=2)
    assert angular_distance(model.theta0, 0.3, 2) < 0.02
    for angle in (-2.0, 0.9):
        img, _ = scene(rng, RECTANGLE, (180, 150, angle, 1.1), patch=False)
        est = estimate_pose(model, compute_features(img), rng=np.random.default_rng(1))
        rots = [m.pose[2] - (angle - 0.3) for m in est.modes]
        # two modes, at the true rotation and half a turn from it, scoring alike
        assert len(est.modes) >= 2
        near = [i for i, r in enumerate(rots) if angular_distance(r, 0.0) < 0.05]
        flip = [i for i, r in enumerate(rots) if angular_distance(r, np.pi) < 0.05]
        assert near and flip
        assert abs(est.modes[near[0]].score - est.modes[flip[0]].score) < 0.05
        for i in near + flip:
            assert np.hypot(*(est.modes[i].pose[:2] - [180, 150])) < 1.5
        # the reported angle is the axis wrapped to the order-2 period
        assert -np.pi / 2 <= est.theta < np.pi / 2
        assert angular_distance(est.theta, angle, 2) < 0.03


def test_part_out_of_view_is_flagged_lost_not_found(model):
    rng = np.random.default_rng(8)
    for _ in range(3):
        est = estimate_pose(model, compute_features(background(rng)), lost_score=0.3)
        assert est.lost and est.score < 0.3
    # half out of the image at the border: still found where it is visible
    pose = (380.0, 160.0, 0.0, 1.0)
    img, _ = scene(rng, ASYMMETRIC, pose)
    est = estimate_pose(model, compute_features(img))
    assert est.score < 0.9


def test_empty_and_featureless_models_are_refused():
    img = np.full((120, 160, 3), 128, np.uint8)
    with pytest.raises(InputError, match="empty"):
        learn_model(img, np.zeros((120, 160), bool))
    with pytest.raises(InputError, match="does not match"):
        learn_model(img, np.ones((10, 10), bool))
    mask = np.zeros((120, 160), bool)
    mask[40:80, 50:110] = True  # a region with nothing in it
    with pytest.raises(InputError, match="edge points"):
        learn_model(img, mask)


def test_score_is_one_at_the_model_view_and_falls_off(model):
    rng = np.random.default_rng(11)
    img, _ = scene(rng, ASYMMETRIC, MODEL_POSE)
    f = compute_features(img)
    c = model.center
    poses = np.array(
        [
            [c[0], c[1], 0, 1, 0, 0],
            [c[0] + 2, c[1], 0, 1, 0, 0],
            [c[0], c[1], 0.1, 1, 0, 0],
            [c[0] + 15, c[1], 0, 1, 0, 0],
        ]
    )
    s = score_poses(model, f, poses)
    assert s[0] == pytest.approx(1.0, abs=1e-3)
    assert s[0] > s[1] > s[3] and s[0] > s[2] > s[3]


def test_systematic_resample_follows_the_weights():
    rng = np.random.default_rng(0)
    idx = systematic_resample(np.array([0.0, 3.0, 1.0, 0.0]), 400, rng)
    counts = np.bincount(idx, minlength=4)
    assert counts[0] == 0 and counts[3] == 0 and counts[1] == 300 and counts[2] == 100


def test_search_can_be_restricted_to_a_window(model):
    rng = np.random.default_rng(21)
    img = background(rng)
    from .synthetic import draw_part

    draw_part(img, ASYMMETRIC, (110, 100, 0.2, 1.0))
    draw_part(img, ASYMMETRIC, (300, 220, -1.0, 1.0))
    f = compute_features(img)
    near = estimate_pose(model, f, SearchParams(), center=(300, 220), radius=20)
    assert np.hypot(*(near.pose[:2] - true_center(model, (300, 220, -1.0, 1.0)))) < 1.5


def test_pairings_in_range_are_exactly_those_of_every_pairing():
    """The tracking window's Hough votes come from the pairings found among the sorted
    image angles; they must be the very pairings (and rotations, to the bit) that testing
    every one of the 2 M J gives, across the wrap of the circle and at its ends."""
    rng = np.random.default_rng(0)
    for trial in range(200):
        m_pts, j_pts = int(rng.integers(1, 40)), int(rng.integers(1, 300))
        phi = rng.uniform(-4, 4, m_pts)
        psi = rng.uniform(0, math.pi, j_pts).astype(np.float32).astype(np.float64)
        if trial % 5 == 0:  # equal angles: rotations of exactly 0 and pi
            psi[:3] = 0.0
            phi[:2] = psi[0]
        centre = float(rng.uniform(-7, 7))
        half = float(rng.choice([0.0, 0.05, 0.4, 1.5, 3.0, math.pi]))
        dphi = psi[None, :] - phi[:, None]
        alpha = np.mod(np.concatenate([dphi, dphi + np.pi]), TWO_PI)
        ok = angular_distance(alpha, centre) <= half
        mm, jj = np.nonzero(ok)
        want = sorted(zip((mm % m_pts).tolist(), jj.tolist(), alpha[ok].tolist(), strict=True))
        m, j, a = _pairings_in_range(phi, psi, (centre, half))
        assert sorted(zip(m.tolist(), j.tolist(), a.tolist(), strict=True)) == want
