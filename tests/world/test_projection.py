"""Rendering agrees with the pinhole model: markers, object centres, recorded calibration."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from taskverify.dataset import Workspace, read_cameras
from taskverify.types import Pose3D
from taskverify.world.sim import PyBulletWorld
from taskverify.world.truth import MASK_LABELS

from .conftest import small_spec

POINTS = np.array(
    [
        [0.60, 0.00, 0.12],
        [0.52, 0.09, 0.05],
        [0.68, -0.08, 0.20],
        [0.47, -0.06, 0.02],
        [0.72, 0.10, 0.08],
    ]
)


def _centroid(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


def _marker_centroids(world: PyBulletWorld, point) -> dict[str, np.ndarray]:
    world.remove_markers()
    world.add_marker(point, radius=0.007)
    obs = world.observe()
    return {c: _centroid(m == MASK_LABELS["marker"]) for c, m in obs.masks.items()}


@pytest.fixture(scope="module")
def world():
    w = PyBulletWorld(small_spec("insertion"), sensor_noise=False)
    w.reset(
        "red_square_peg",
        seed=1,
        condition="same",
        object_pose=Pose3D(np.array([0.3, 0.4, 0.6])),
        hand=False,
    )
    yield w
    w.close()


def test_marker_centroid_lands_on_its_projection(world):
    for p in POINTS:
        got = _marker_centroids(world, p)
        for name, cam in world.cameras.items():
            assert np.linalg.norm(got[name] - cam.project(p)) < 1.0, (name, p)


@pytest.mark.parametrize("instance", ["red_square_peg", "yellow_wide_peg"])
def test_object_centre_matches_mask_centroid(instance):
    """A symmetric, unoccluded object near the middle of both views: the projected true
    centre is the mask's centroid, up to perspective, which is small there (boxes 9-10 cm
    tall; an 11 cm cylinder's top, nearer the camera, already pulls it ~1.6 px)."""
    world = PyBulletWorld(small_spec("insertion", (instance,)), sensor_noise=False)
    world.reset(instance, seed=1, condition="same", hand=False, target_pose=(0.95, 0.45, 0.0))
    for pos, yaw in (([0.60, 0.0, 0.005], 0.3), ([0.62, -0.03, 0.03], -0.8)):
        q = Rotation.from_euler("z", yaw).as_quat()
        world.set_object_pose(Pose3D(np.array(pos), q))
        obs = world.observe()
        for name in world.cameras:
            truth = obs.truth["views"][name]["object"]
            c = _centroid(obs.masks[name] == MASK_LABELS["object"])
            assert truth["visible_fraction"] > 0.95
            assert np.hypot(truth["x"] - c[0], truth["y"] - c[1]) < 1.5, name
    world.close()


def test_recorded_calibration_reprojects_onto_rendered_pixels(tiny_recording):
    root, spec, _ = tiny_recording
    cams = read_cameras(Workspace(root).cameras_json(spec.name), required=["base", "side"])
    assert {c.name for c in spec.cameras} == set(cams)
    with PyBulletWorld(spec, sensor_noise=False) as w:
        w.reset(
            spec.instances[0].name,
            seed=3,
            condition="same",
            object_pose=Pose3D(np.array([0.3, 0.4, 0.6])),
            hand=False,
        )
        for p in POINTS[:3]:
            got = _marker_centroids(w, p)
            for name, cam in cams.items():
                assert cam.size == (400, 320)
                assert np.linalg.norm(got[name] - cam.project(p)) < 1.0


def test_bumped_camera_renders_elsewhere_but_calibration_stays_nominal():
    with PyBulletWorld(small_spec("insertion"), sensor_noise=False) as w:
        nominal = w.cameras
        w.reset(
            "red_square_peg",
            seed=5,
            condition="camera",
            object_pose=Pose3D(np.array([0.3, 0.4, 0.6])),
            hand=False,
        )
        assert all(np.array_equal(w.cameras[n].R, nominal[n].R) for n in nominal)
        p = POINTS[0]
        got = _marker_centroids(w, p)
        for name, cam in w.render_cameras.items():
            angle = np.degrees(
                np.arccos(np.clip((np.trace(cam.R @ nominal[name].R.T) - 1) / 2, -1, 1))
            )
            assert 2.0 - 1e-6 <= angle <= 4.0 + 1e-6
            assert np.linalg.norm(got[name] - cam.project(p)) < 1.0
            assert np.linalg.norm(got[name] - nominal[name].project(p)) > 5.0
