"""Feature maps and their look-ups."""

import math

import cv2
import numpy as np
import pytest

from taskverify.extraction.features import (
    _blur,
    _edge_maps,
    compute_features,
    sample_bilinear,
    sample_binned,
    sample_edges,
    without_edges,
)
from taskverify.types import check_image


def test_sample_binned_is_trilinear_and_circular():
    rng = np.random.default_rng(0)
    stack = rng.random((6, 7, 4)).astype(np.float32)
    # at a pixel and a bin centre: the stored value
    a_centre = (2 + 0.5) * np.pi / 4
    v = sample_binned(stack, np.array([3.0]), np.array([2.0]), np.array([a_centre]), np.pi)
    assert v[0] == pytest.approx(stack[2, 3, 2], abs=1e-6)
    # half-way between pixels and bins: the mean of the 8 neighbours
    x, y, a = 3.5, 2.5, 3.0 * np.pi / 4
    v = sample_binned(stack, np.array([x]), np.array([y]), np.array([a]), np.pi)
    assert v[0] == pytest.approx(stack[2:4, 3:5, 2:4].mean(), abs=1e-6)
    # orientation wraps: between the last and the first bin
    v = sample_binned(stack, np.array([1.0]), np.array([1.0]), np.array([np.pi]), np.pi)
    assert v[0] == pytest.approx(0.5 * (stack[1, 1, 3] + stack[1, 1, 0]), abs=1e-6)
    # a full period later: the same value
    w = sample_binned(stack, np.array([1.0]), np.array([1.0]), np.array([2 * np.pi]), np.pi)
    assert w[0] == pytest.approx(v[0], abs=1e-6)
    # outside the image: 0
    out = sample_binned(
        stack, np.array([-1.0, 7.5]), np.array([1.0, 1.0]), np.array([0.3, 0.3]), np.pi
    )
    assert np.all(out == 0)


def test_sample_bilinear_matches_interpolation():
    img = np.arange(5 * 6 * 2, dtype=np.float32).reshape(5, 6, 2)
    v, inside = sample_bilinear(img, np.array([2.25]), np.array([1.5]))
    expect = 0.5 * (0.75 * img[1, 2] + 0.25 * img[1, 3]) + 0.5 * (
        0.75 * img[2, 2] + 0.25 * img[2, 3]
    )
    assert np.allclose(v[0], expect) and inside[0]
    assert not sample_bilinear(img, np.array([6.0]), np.array([1.0]))[1][0]


def test_edges_of_a_rectangle_have_the_right_orientation():
    img = np.full((80, 100, 3), 90, np.uint8)
    img[20:60, 30:70] = (210, 40, 30)
    f = compute_features(img)
    xy, ang = f.edge_xy, f.edge_angle
    left = (np.abs(xy[:, 0] - 29.5) < 1.5) & (xy[:, 1] > 25) & (xy[:, 1] < 55)
    top = (np.abs(xy[:, 1] - 19.5) < 1.5) & (xy[:, 0] > 35) & (xy[:, 0] < 65)
    assert left.sum() > 20 and top.sum() > 20
    # the gradient across a vertical edge points along x (angle 0 mod pi), across a
    # horizontal one along y (pi / 2)
    assert np.median(np.minimum(ang[left], np.pi - ang[left])) < 0.1
    assert np.median(np.abs(ang[top] - np.pi / 2)) < 0.1
    # the fine edge map is high on the edge at its orientation, low across it
    x_edge = np.array([float(np.median(xy[left, 0]))])
    on = sample_edges(f, x_edge, np.array([40.0]), np.array([0.0]))
    across = sample_edges(f, x_edge, np.array([40.0]), np.array([np.pi / 2]))
    off = sample_edges(f, np.array([45.0]), np.array([40.0]), np.array([0.0]))
    assert on[0] > 0.7 and across[0] < 0.2 * on[0] and off[0] < 0.05
    coarse = sample_edges(f, np.array([29.5]), np.array([40.0]), np.array([0.0]), fine=False)
    assert coarse[0] > 0.3


def test_a_uniform_image_has_no_edges_and_bad_input_is_refused():
    f = compute_features(np.full((40, 50, 3), 128, np.uint8))
    assert len(f.edge_xy) == 0 and float(f.gradients.max()) == 0.0
    with pytest.raises(ValueError):
        compute_features(np.zeros((40, 50), np.uint8))
    assert check_image(np.zeros((4, 4, 3), np.uint8)) is not None
    assert math.isfinite(float(f.lab.mean()))


def _clutter(h: int, w: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.full((h, w, 3), 90, np.uint8)
    for _ in range(25):
        x, y = rng.integers(0, w), rng.integers(0, h)
        cv2.rectangle(
            img,
            (x, y),
            (x + rng.integers(5, 60), y + rng.integers(5, 60)),
            rng.integers(0, 255, 3).tolist(),
            -1,
        )
    return img


@pytest.mark.parametrize("size", [(120, 160), (121, 157)])
def test_without_edges_equals_maps_rebuilt_from_the_edges_left(size):
    """Explaining edges away patches the maps only near them; every value must be what
    rebuilding the whole maps from the remaining edges gives, also at the image borders
    and for an odd size (whose last row and column are in no coarse cell; such an image's
    features failed in OpenCV's resize before)."""
    h, w = size
    feats = compute_features(_clutter(h, w, 3))
    rng = np.random.default_rng(0)
    for x0, y0, bw, bh in [(-10, -10, 40, 30), (50, 40, 30, 50), (w - 20, h - 15, 40, 40)] + [
        (int(rng.integers(0, w)), int(rng.integers(0, h)), int(rng.integers(3, 80)), 20)
        for _ in range(4)
    ]:
        mask = np.zeros((h, w), bool)
        mask[max(0, y0) : y0 + bh, max(0, x0) : x0 + bw] = True
        got = without_edges(feats, mask)
        keep = ~mask[feats.edge_xy[:, 1].astype(int), feats.edge_xy[:, 0].astype(int)]
        assert (~keep).any()
        xy = feats.edge_xy[keep]
        idx = xy[:, 1].astype(np.int64) * w + xy[:, 0].astype(np.int64)
        fine, coarse = _edge_maps(idx, feats.edge_angle[keep], (h, w), feats.params)
        np.testing.assert_array_equal(got.edges_fine, fine)
        np.testing.assert_array_equal(got.edges_coarse, coarse)
        assert len(got.edge_xy) == keep.sum()
        assert not (got.edge_mask & mask).any()
    # nothing under the mask: the same features back, and the input's maps untouched
    before = feats.edges_fine.copy()
    assert without_edges(feats, np.zeros((h, w), bool)) is feats
    np.testing.assert_array_equal(feats.edges_fine, before)


def test_the_blur_is_opencvs_gaussian_blur():
    x = np.random.default_rng(1).random((40, 52, 16)).astype(np.float32)
    for sigma in (0.8, 1.2, 1.5, 3.0):
        want = cv2.GaussianBlur(x, (0, 0), sigma, borderType=cv2.BORDER_CONSTANT)
        np.testing.assert_array_equal(_blur(x, sigma), want)
