"""Triangulated tracks, outlier rejection, 3-D axes, phases."""

import math

import numpy as np

from taskverify.extraction.trajectory import (
    axis_direction,
    axis_yaw,
    phases,
    reject_jumps,
    relative_yaw,
    triangulate_track,
)

from .synthetic import cameras_3d


def _project(cams, pts):
    return np.stack([c.project(pts) for c in cams])


def test_triangulate_track_exact_and_rejects_disagreeing_views():
    cams = list(cameras_3d().values())
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.15], (6, 3))
    px = _project(cams, pts)
    out, err = triangulate_track(cams, px, max_error_px=1.0)
    assert np.allclose(out, pts, atol=1e-9) and np.all(err < 1e-6)
    px[1, 2] += [25.0, 0.0]  # one camera found something else in frame 2
    px[0, 4] = np.nan  # one camera lost the part in frame 4
    out, err = triangulate_track(cams, px, max_error_px=1.0)
    assert np.all(np.isnan(out[2])) and np.isnan(err[2])
    assert np.all(np.isnan(out[4]))
    keep = [0, 1, 3, 5]
    assert np.allclose(out[keep], pts[keep], atol=1e-9)


def test_reject_jumps_removes_a_spike_only():
    t = np.linspace(0, 1, 9)
    pts = np.stack([0.1 * t, 0.05 * t, 0.2 - 0.1 * t], axis=1)
    pts[4] += [0.05, 0.0, 0.0]
    out = reject_jumps(pts, 0.02)
    assert np.all(np.isnan(out[4]))
    assert np.all(np.isfinite(np.delete(out, 4, axis=0)))


def test_axis_direction_recovers_a_horizontal_axis_and_not_a_vertical_one():
    cams = list(cameras_3d().values())
    centre = np.array([0.02, -0.01, 0.05])
    for yaw in (0.3, -1.2, 2.5):
        d = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        uv = np.stack([c.project(centre) for c in cams])
        th = np.array([float(c.inplane_angle(centre, d)) for c in cams])
        got = axis_direction(cams, uv, th)
        assert got is not None and abs(float(np.dot(got, d))) > 0.9999
        assert abs(axis_yaw(got) - yaw) < 1e-3 or abs(abs(axis_yaw(got) - yaw) - 2 * np.pi) < 1e-3
    up = np.array([0.0, 0.0, 1.0])
    uv = np.stack([c.project(centre) for c in cams])
    th = np.array([float(c.inplane_angle(centre, up)) for c in cams])
    got = axis_direction(cams, uv, th)
    assert got is not None and abs(got[2]) > 0.999
    assert axis_yaw(got) is None  # yaw of a vertical axis is undefined
    assert axis_direction(cams[:1], uv[:1], th[:1]) is None
    assert relative_yaw(None, 0.3, 2) is None
    assert relative_yaw(3.0, -0.1, 2) == pytest_approx(3.1 - np.pi)


def pytest_approx(v):
    import pytest

    return pytest.approx(v, abs=1e-12)


def test_phases_normalise_time():
    assert np.allclose(phases([0.0, 0.1, 0.3, 0.4]), [0, 0.25, 0.75, 1.0])
    assert np.allclose(phases([2.0]), [0.0])
    assert np.allclose(phases([1.0, 1.0, 1.0]), [0.0, 0.5, 1.0])


class _Model:
    """Stand-in for an AppearanceModel: a labelled centre and a pure-scale image map."""

    def __init__(self, center):
        self.center = np.asarray(center, float)

    def linear_map(self, pose):
        return float(pose[3]) * np.eye(2)


def test_anchor_track_makes_biased_centres_agree():
    from taskverify.extraction.trajectory import anchor_point, anchor_track

    cams = list(cameras_3d().values())
    X = np.array([0.01, 0.02, 0.06])
    # each camera's labelled centre is the image of a different point of the part
    up, side = np.array([0.0, 0.0, 0.04]), np.array([0.03, -0.03, 0.0])
    centres = [cams[0].project(X + up), cams[1].project(X + side)]
    models = [_Model(c) for c in centres]
    shift = np.array([6.0, -4.0])  # the part moves the same in both images (a test value)
    poses = np.full((2, 3, 6), np.nan)
    for c in range(2):
        poses[c, 0] = [*centres[c], 0, 1, 0, 0]
        poses[c, 1] = [*(centres[c] + shift), 0, 1, 0, 0]
    px = anchor_track(cams, models, poses)
    X0 = anchor_point(cams, np.stack(centres))
    for c in range(2):
        assert np.allclose(px[c, 0], cams[c].project(X0), atol=1e-9)
        assert np.allclose(px[c, 1] - px[c, 0], shift, atol=1e-9)
    assert np.all(np.isnan(px[:, 2]))  # lost in frame 2
    _, err = triangulate_track(cams, px[:, :1], max_error_px=1.0)
    assert err[0] < 1e-6  # the anchor's images agree exactly at frame 0
    _, raw = triangulate_track(cams, np.stack(centres)[:, None], max_error_px=100.0)
    assert raw[0] > 5.0  # the raw centres do not
