"""Camera calibration: the board's corner order, the solver, undistortion, and
``record --calibration`` -> ``calibrate`` against the simulator's true cameras."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from taskverify.calibration import Board, find_corners
from taskverify.calibration.solve import _calibrate_views, world_from_board
from taskverify.cli.main import main
from taskverify.dataset.cameras import read_cameras
from taskverify.dataset.undistort import Undistorter
from taskverify.errors import InputError
from taskverify.geometry.camera import PinholeCamera
from tests.test_bad_input import snapshot


def _rotation_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    c = (np.trace(R1 @ R2.T) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def _view(board: Board, cam: PinholeCamera, T: np.ndarray, px: int = 16) -> np.ndarray:
    """The printed board seen by ``cam`` with the board frame at ``T`` (a homography
    warp of :meth:`Board.image`, grey around it)."""
    import cv2

    img = board.image(px)
    h = img.shape[0]
    s, m = board.square, 1
    # texture pixel (u, v) centre -> board point: x = (u + 0.5) / px * s - (1 + m) s,
    # y runs up the picture
    tex = np.array([[0, 0], [img.shape[1], 0], [0, h], [img.shape[1], h]], float) - 0.5
    xy = np.stack(
        [(tex[:, 0] + 0.5) / px * s - (1 + m) * s, (h - tex[:, 1] - 0.5) / px * s - (1 + m) * s], 1
    )
    world = np.c_[xy, np.zeros(4)] @ T[:3, :3].T + T[:3, 3]
    H = cv2.getPerspectiveTransform(tex.astype(np.float32), cam.project(world).astype(np.float32))
    return cv2.warpPerspective(img, H, cam.size, borderValue=(128, 128, 128))


CAM = PinholeCamera.look_at("c", (0.0, -0.05, 0.5), (0.0, 0.0, 0.0), fov_y_deg=40)


@pytest.mark.parametrize("yaw", [0.0, 90.0, 180.0, 270.0, 37.0])
def test_every_turn_of_the_board_names_the_same_corner_first(yaw):
    board = Board(9, 6, 0.02)
    T = world_from_board(-0.08, -0.05, 0.0, 0.0)
    T = world_from_board(0, 0, 0, yaw) @ T
    corners = find_corners(_view(board, CAM, T), board)
    assert corners is not None
    truth = CAM.project(board.object_points @ T[:3, :3].T + T[:3, 3])
    assert np.abs(corners - truth).max() < 0.5


def test_a_board_that_looks_the_same_turned_round_is_refused():
    with pytest.raises(InputError, match="one odd and one even"):
        Board(8, 6, 0.02)
    with pytest.raises(InputError, match="COLSxROWS"):
        Board.parse("9by6", 0.02)


def test_radial_distortion_is_recovered_and_undistorted():
    import cv2

    board = Board(9, 6, 0.02)
    K = np.array([[500.0, 0, 199.5], [0, 500.0, 159.5], [0, 0, 1]])
    dist = np.array([-0.25, 0.08, 0.0, 0.0, 0.0])
    rng = np.random.default_rng(0)
    obj = board.object_points.astype(np.float32)
    found = {}
    for k in range(12):
        rvec = rng.uniform(-0.5, 0.5, 3) + np.array([np.pi, 0, 0])
        tvec = np.array([rng.uniform(-0.12, 0.0), rng.uniform(-0.08, 0.0), rng.uniform(0.3, 0.5)])
        img, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
        found[k] = img.reshape(-1, 2) + rng.normal(0, 0.05, (len(obj), 2))
    found[99] = found[0] + rng.normal(0, 3.0, found[0].shape)  # a view with corners astray
    Kf, df, rms, kept = _calibrate_views(found, obj, (400, 320))
    assert 99 not in kept and len(kept) == 12
    assert rms < 0.1
    assert abs(Kf[0, 0] - 500) < 2 and np.abs(df.ravel()[:2] - dist[:2]).max() < 0.02

    cam = PinholeCamera("c", Kf, np.eye(3), np.zeros(3), 400, 320, tuple(df.ravel()))
    raw = np.zeros((320, 400, 3), np.uint8)
    point = np.array([[0.09, 0.07, 0.25]])  # near a corner of the view, where distortion is large
    uv_raw, _ = cv2.projectPoints(point, np.zeros(3), np.zeros(3), Kf, df)
    x, y = np.rint(uv_raw.ravel()).astype(int)
    raw[y - 1 : y + 2, x - 1 : x + 2] = 255
    out = Undistorter(cam)(raw)
    ys, xs = np.nonzero(out[..., 0] > 60)
    uv = cam.project(point)[0]
    assert np.hypot(xs.mean() - uv[0], ys.mean() - uv[1]) < 1.0
    assert np.hypot(uv[0] - x, uv[1] - y) > 5  # the distortion moved it visibly
    assert Undistorter(CAM)(raw) is raw  # no distortion: the frame as it is


def test_distortion_round_trips_through_cameras_json(tmp_path):
    from taskverify.dataset.cameras import write_cameras

    cam = CAM.with_extrinsics(CAM.R, CAM.t)
    cams = {
        "a": PinholeCamera("a", cam.K, cam.R, cam.t, 400, 320, (-0.2, 0.05, 0.0, 0.0, 0.0)),
        "b": cam,
    }
    write_cameras(tmp_path / "cameras.json", cams)
    back = read_cameras(tmp_path / "cameras.json")
    assert back["a"].distortion == (-0.2, 0.05, 0.0, 0.0, 0.0)
    assert back["b"].distortion == ()
    assert "distortion" not in json.loads((tmp_path / "cameras.json").read_text())["cameras"]["b"]
    with pytest.raises(InputError, match="distortion"):
        PinholeCamera("a", cam.K, cam.R, cam.t, 400, 320, (0.1, 0.2, 0.3))


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    """Checkerboard views rendered in the simulated insertion cell."""
    root = tmp_path_factory.mktemp("calibration")
    rc = main(["record", str(root / "ws"), "--task", "insertion", "--calibration", "--views", "10"])
    assert rc == 0
    return root / "ws" / "calibration" / "insertion"


def _calibrate(ws, views, *extra) -> int:
    truth = json.loads((views / "truth.json").read_text())
    pose = ",".join(str(v) for v in truth["board_pose"])
    argv = ["calibrate", str(ws), "--task", "insertion", "--board", "9x6", "--square", "0.02"]
    argv += ["--images", f"base={views / 'base'}", "--images", f"side={views / 'side'}"]
    try:
        return main([*argv, f"--board-pose={pose}", *extra])
    except SystemExit as exc:
        return exc.code


def test_calibrate_recovers_the_simulated_cameras(views, tmp_path, capsys):
    assert _calibrate(tmp_path / "ws", views) == 0
    out = capsys.readouterr().out
    assert out.count("views kept, RMS") == 2
    truth = json.loads((views / "truth.json").read_text())["cameras"]
    got = read_cameras(tmp_path / "ws" / "recordings" / "insertion" / "cameras.json")
    report = json.loads((tmp_path / "ws/recordings/insertion/calibration.json").read_text())
    for name in ("base", "side"):
        true = PinholeCamera.from_dict(name, truth[name])
        assert report["cameras"][name]["rms_px"] < 1.0
        assert np.linalg.norm(got[name].center - true.center) < 0.005
        assert _rotation_deg(got[name].R, true.R) < 0.5


def _refused(capsys, ws, views, *extra, says: str):
    before = snapshot(ws)
    rc = _calibrate(ws, views, *extra)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and says in err[0], err
    assert snapshot(ws) == before


def test_bad_calibrations_write_nothing(views, tmp_path, capsys):
    ws = tmp_path / "ws"
    few = tmp_path / "few"
    shutil.copytree(views, few)
    for f in sorted((few / "side").glob("*.png"))[2:]:
        f.unlink()
    _refused(capsys, ws, few, says="need at least 6 views")
    blank = tmp_path / "blank"
    shutil.copytree(views, blank)
    import cv2

    for f in (blank / "base").glob("*.png"):
        cv2.imwrite(str(f), np.full((320, 400, 3), 90, np.uint8))
    _refused(capsys, ws, blank, says="found in 0 of 11 images")
    sizes = tmp_path / "sizes"
    shutil.copytree(views, sizes)
    cv2.imwrite(str(sizes / "side" / "005.png"), np.zeros((240, 320, 3), np.uint8))
    _refused(capsys, ws, sizes, says="320 x 240 pixels")
    _refused(capsys, ws, views, "--board", "8x6", says="one odd and one even")
    _refused(capsys, ws, views, "--world", f"base={views / 'side' / '001.png'}", says="world view")
    (ws / "recordings" / "insertion" / "demo" / "mine").mkdir(parents=True)
    _refused(capsys, ws, views, says="already holds demo episodes")


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 4])
def test_calibrate_at_full_size_meets_the_targets(tmp_path, seed):
    """20 views per camera, as the docs advise: within 1 px RMS, 5 mm and 0.5 degrees of
    the simulator's cameras."""
    from taskverify.calibration import calibrate_cameras
    from taskverify.dataset import Workspace
    from taskverify.tasks import load_task
    from taskverify.world.checkerboard import record_calibration

    board = Board(9, 6, 0.02)
    rec = record_calibration(Workspace(tmp_path), load_task("insertion"), board, 20, seed)
    truth = json.loads((rec.folder / "truth.json").read_text())
    got = calibrate_cameras({c: rec.folder / c for c in truth["cameras"]}, board, rec.board_pose)
    for name, cal in got.items():
        true = PinholeCamera.from_dict(name, truth["cameras"][name])
        assert cal.rms < 1.0 and cal.world_rms < 1.0
        assert np.linalg.norm(cal.camera.center - true.center) < 0.005
        assert _rotation_deg(cal.camera.R, true.R) < 0.5
