import cv2
import numpy as np
import pytest

from taskverify.errors import InputError
from taskverify.geometry import PinholeCamera
from taskverify.geometry.angles import wrap_angle


def random_camera(rng: np.random.Generator, name: str = "cam") -> PinholeCamera:
    eye = rng.uniform([-1, -1, 0.3], [1, 1, 1.2])
    target = rng.uniform(-0.1, 0.1, 3)
    cam = PinholeCamera.look_at(name, eye, target, fov_y_deg=rng.uniform(30, 70))
    K = cam.K.copy()
    K[0, 0] *= rng.uniform(0.9, 1.1)  # non-square pixels and an off-centre principal point
    K[0, 2] += rng.uniform(-10, 10)
    K[1, 2] += rng.uniform(-10, 10)
    return PinholeCamera(name, K, cam.R, cam.t, cam.width, cam.height)


def points_in_front(rng, n=50):
    return rng.uniform(-0.15, 0.15, (n, 3))


@pytest.mark.parametrize("seed", range(5))
def test_projection_matches_opencv(seed):
    rng = np.random.default_rng(seed)
    cam = random_camera(rng)
    pts = points_in_front(rng)
    rvec, _ = cv2.Rodrigues(cam.R)
    ref, _ = cv2.projectPoints(pts, rvec, cam.t, cam.K, None)
    np.testing.assert_allclose(cam.project(pts), ref[:, 0, :], atol=1e-6)


def test_look_at_centres_target_and_has_image_up():
    cam = PinholeCamera.look_at("c", [1.0, 0.0, 1.0], [0.0, 0.0, 0.0], width=400, height=320)
    np.testing.assert_allclose(cam.project([0.0, 0.0, 0.0]), [199.5, 159.5], atol=1e-9)
    above = cam.project([0.0, 0.0, 0.1])
    assert above[1] < 159.5  # world up is image up (smaller row)
    np.testing.assert_allclose(cam.center, [1.0, 0.0, 1.0], atol=1e-12)


def test_backproject_inverts_project():
    rng = np.random.default_rng(1)
    cam = random_camera(rng)
    pts = points_in_front(rng)
    uv, z = cam.project(pts, return_depth=True)
    np.testing.assert_allclose(cam.backproject(uv, z), pts, atol=1e-12)


def test_points_behind_camera_are_nan():
    cam = PinholeCamera.look_at("c", [1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    uv = cam.project(np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert np.isnan(uv[0]).all() and np.isfinite(uv[1]).all()


def test_inplane_angle_matches_projected_segment():
    rng = np.random.default_rng(2)
    cam = random_camera(rng)
    origin = np.array([0.02, -0.01, 0.03])
    for _ in range(20):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        a, b = cam.project(np.stack([origin, origin + 1e-6 * d]))
        expected = np.arctan2(b[1] - a[1], b[0] - a[0])
        got = cam.inplane_angle(origin, d)
        assert abs(wrap_angle(got - expected)) < 1e-5


def test_gl_matrices_match_pinhole_projection():
    """The OpenGL view/projection pair maps a point to the same pixel as K [R | t]."""
    rng = np.random.default_rng(3)
    cam = random_camera(rng)
    V = np.array(cam.gl_view_matrix()).reshape(4, 4, order="F")
    P = np.array(cam.gl_projection_matrix(0.01, 10.0)).reshape(4, 4, order="F")
    pts = points_in_front(rng, 20)
    clip = (P @ V @ np.c_[pts, np.ones(len(pts))].T).T
    ndc = clip[:, :3] / clip[:, 3:]
    u = (ndc[:, 0] + 1) / 2 * cam.width - 0.5
    v = (1 - ndc[:, 1]) / 2 * cam.height - 0.5
    np.testing.assert_allclose(np.c_[u, v], cam.project(pts), atol=1e-6)
    assert np.all(np.abs(ndc[:, 2]) < 1)  # inside the depth range


def test_camera_validation_names_field():
    with pytest.raises(InputError, match=r"c\.R.*rotation"):
        PinholeCamera("c", np.eye(3), np.eye(3) * 2, np.zeros(3), 400, 320)
    with pytest.raises(InputError, match=r"c\.K.*shape"):
        PinholeCamera("c", np.eye(2), np.eye(3), np.zeros(3), 400, 320)
    with pytest.raises(InputError, match=r"c\.width"):
        PinholeCamera("c", np.eye(3), np.eye(3), np.zeros(3), 0, 320)
    with pytest.raises(InputError, match=r"side\.t.*missing"):
        PinholeCamera.from_dict(
            "side", {"K": np.eye(3).tolist(), "R": np.eye(3).tolist(), "width": 4, "height": 4}
        )


def test_dict_round_trip():
    cam = random_camera(np.random.default_rng(4), "base")
    again = PinholeCamera.from_dict("base", cam.to_dict())
    np.testing.assert_array_equal(again.projection_matrix, cam.projection_matrix)


def test_point_at_height_inverts_project_onto_a_known_plane():
    cam = PinholeCamera.look_at("c", [0.1, -0.35, 0.5], [0.6, 0.0, 0.05], fov_y_deg=34)
    rng = np.random.default_rng(3)
    pts = np.c_[rng.uniform(0.45, 0.75, (6, 2)), np.full(6, 0.03)]
    back = cam.point_at_height(cam.project(pts), 0.03)
    np.testing.assert_allclose(back, pts, atol=1e-9)
    # a plane above the camera lies behind it for rays looking down: no point
    assert np.isnan(cam.point_at_height(cam.project(pts[:1]), 0.8)).all()


def test_a_camera_looking_straight_down_is_built_and_sees_its_target_at_the_centre():
    cam = PinholeCamera.look_at("top", [0.6, 0.0, 0.8], [0.6, 0.0, 0.0], width=40, height=32)
    np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(cam.R) > 0
    uv = cam.project(np.array([[0.6, 0.0, 0.0]]))[0]
    np.testing.assert_allclose(uv, [(40 - 1) / 2, (32 - 1) / 2], atol=1e-9)


def test_a_camera_at_its_target_is_refused():
    with pytest.raises(ValueError, match="coincide"):
        PinholeCamera.look_at("x", [0.1, 0.2, 0.3], [0.1, 0.2, 0.3])
