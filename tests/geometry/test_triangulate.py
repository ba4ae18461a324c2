import cv2
import numpy as np
import pytest

from taskverify.geometry import PinholeCamera, reprojection_error, triangulate, triangulate_dlt

from .test_camera import points_in_front, random_camera


@pytest.mark.parametrize("seed", range(4))
def test_noise_free_points_recovered(seed):
    rng = np.random.default_rng(seed)
    cams = [random_camera(rng, f"c{i}") for i in range(2 + seed % 2)]
    pts = points_in_front(rng, 100)
    uv = np.stack([c.project(pts) for c in cams])
    est = triangulate(cams, uv)
    assert np.abs(est - pts).max() < 1e-9
    assert np.abs(triangulate_dlt(cams, uv) - pts).max() < 1e-9


def test_two_view_matches_opencv():
    rng = np.random.default_rng(10)
    cams = [random_camera(rng, "a"), random_camera(rng, "b")]
    pts = points_in_front(rng, 30)
    uv = np.stack([c.project(pts) for c in cams])
    P0, P1 = cams[0].projection_matrix, cams[1].projection_matrix

    def opencv(obs):
        X = cv2.triangulatePoints(P0, P1, obs[0].T, obs[1].T)
        return (X[:3] / X[3]).T

    assert np.abs(opencv(uv) - pts).max() < 1e-9
    assert np.abs(triangulate(cams, uv) - opencv(uv)).max() < 1e-9
    # With noise, OpenCV's algebraic (pixel-space DLT) solution is not the least-squares one;
    # ours is refined on the reprojection error, so it never reprojects worse.
    noisy = uv + rng.normal(0, 0.5, uv.shape)
    ours = reprojection_error(cams, triangulate(cams, noisy), noisy)
    theirs = reprojection_error(cams, opencv(noisy), noisy)
    assert np.all(ours <= theirs + 1e-9)


def rig():
    """Two cameras 90 degrees apart, 1.28 m from the origin (like the sim's set-up)."""
    return [
        PinholeCamera.look_at("base", [1.0, 0.0, 0.8], [0, 0, 0], fov_y_deg=40),
        PinholeCamera.look_at("side", [0.0, 1.0, 0.8], [0, 0, 0], fov_y_deg=40),
    ]


def test_noisy_observations_error_reported():
    """0.5 px noise on both views: the 3-D error is measured and printed (`pytest -s`), and
    bounded by what the rig's geometry predicts (noise x distance / focal length per axis)."""
    rng = np.random.default_rng(11)
    cams = rig()
    pts = points_in_front(rng, 2000)
    uv = np.stack([c.project(pts) for c in cams]) + rng.normal(0, 0.5, (2, 2000, 2))
    dlt = triangulate_dlt(cams, uv)
    est, err = triangulate(cams, uv, return_error=True)
    e_dlt = np.linalg.norm(dlt - pts, axis=1)
    e_ref = np.linalg.norm(est - pts, axis=1)
    r_dlt = reprojection_error(cams, dlt, uv)
    per_axis = 0.5 * np.linalg.norm(cams[0].center) / cams[0].K[0, 0]
    print(
        f"\n0.5 px noise: 3-D error median {1e3 * np.median(e_ref):.3f} mm, 95% "
        f"{1e3 * np.quantile(e_ref, 0.95):.3f} mm (DLT median {1e3 * np.median(e_dlt):.3f} "
        f"mm; predicted per axis {1e3 * per_axis:.3f} mm); reprojection RMS median "
        f"{np.median(err):.3f} px (DLT {np.median(r_dlt):.3f} px)"
    )
    assert np.all(err <= r_dlt + 1e-9)  # refinement never increases the reprojection error
    assert np.median(err) < 0.5
    assert np.median(e_ref) < 2.5 * per_axis


def test_missing_views():
    rng = np.random.default_rng(12)
    cams = [random_camera(rng, f"c{i}") for i in range(3)]
    pts = points_in_front(rng, 10)
    uv = np.stack([c.project(pts) for c in cams])
    uv[0, :5] = np.nan  # camera 0 misses five points: two views remain
    uv[1, 8:] = np.nan
    uv[2, 8:] = np.nan  # points 8, 9 seen by one camera only
    est = triangulate(cams, uv)
    assert np.abs(est[:8] - pts[:8]).max() < 1e-9
    assert np.isnan(est[8:]).all()


def test_bad_shapes():
    rng = np.random.default_rng(0)
    cams = [random_camera(rng, "a"), random_camera(rng, "b")]
    with pytest.raises(ValueError, match="shape"):
        triangulate(cams, np.zeros((3, 4, 2)))
    with pytest.raises(ValueError, match="two cameras"):
        triangulate(cams[:1], np.zeros((1, 2)))
