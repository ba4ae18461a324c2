"""Calibrate cameras from checkerboard views with OpenCV: each camera's intrinsics and
distortion (``calibrateCamera``), then every camera's pose in one world frame from one
view of a board lying still where every camera sees it (``solvePnP``).

The world frame is the board's (:mod:`taskverify.calibration.board`) moved by
``board_pose`` = ``(x, y, z, yaw)``: where the board's origin lies in the frame the cameras
are wanted in (the robot's base frame, for guidance), and its turn about that frame's
vertical axis. The board is taken to lie flat, face up.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from taskverify.calibration.board import Board, find_corners
from taskverify.dataset.frames import IMAGE_SUFFIXES
from taskverify.dataset.io import read_image
from taskverify.errors import InputError
from taskverify.geometry.camera import PinholeCamera

MIN_VIEWS = 6  # board views per camera below which the intrinsics are not trusted
# a view whose RMS reprojection error is over OUTLIER_FACTOR times the median of the views
# (and over OUTLIER_FLOOR_PX) is left out of the intrinsic calibration
OUTLIER_FACTOR = 3.0
OUTLIER_FLOOR_PX = 0.3


@dataclass(frozen=True)
class CameraCalibration:
    """One camera's calibration and how well it fits.

    Attributes
    ----------
    camera : PinholeCamera
        Intrinsics, distortion and pose in the world frame.
    rms : float
        RMS reprojection error of the intrinsic calibration over its views, pixels.
    views, found, images : int
        Views the calibration kept, views the whole board was found in, images given.
    world_image : Path
        The view that placed the camera in the world frame.
    world_rms : float
        RMS reprojection error of the board's corners in that view, pixels.
    """

    camera: PinholeCamera
    rms: float
    views: int
    found: int
    images: int
    world_image: Path
    world_rms: float

    def to_dict(self) -> dict:
        return {
            "rms_px": self.rms,
            "views": self.views,
            "found": self.found,
            "images": self.images,
            "world_image": str(self.world_image),
            "world_rms_px": self.world_rms,
        }


def board_images(folder: str | os.PathLike) -> list[Path]:
    """The image files of ``folder``, sorted by name; InputError when there is none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "not a folder of board images")
    files = sorted(
        p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
    )
    if not files:
        raise InputError(folder, f"no images ({', '.join(IMAGE_SUFFIXES)}) in the folder")
    return files


def world_from_board(x: float, y: float, z: float, yaw_deg: float) -> np.ndarray:
    """The board frame's pose in the world, (4, 4): flat, turned ``yaw_deg`` about z."""
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [x, y, z]
    return T


def _detect(files: Sequence[Path], board: Board) -> tuple[tuple[int, int], dict[Path, np.ndarray]]:
    """Image size and the corners found per file; InputError for a file of another size."""
    size = None
    found: dict[Path, np.ndarray] = {}
    for f in files:
        img = read_image(f)
        wh = (img.shape[1], img.shape[0])
        if size is None:
            size = wh
        elif wh != size:
            raise InputError(
                f,
                f"is {wh[0]} x {wh[1]} pixels, the camera's first image "
                f"{files[0].name} {size[0]} x {size[1]}",
            )
        corners = find_corners(img, board)
        if corners is not None:
            found[f] = corners
    return size, found


def _reprojection_rms(obj, img, rvec, tvec, K, dist) -> float:
    import cv2

    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))


def _calibrate_views(
    found: dict[Path, np.ndarray], obj: np.ndarray, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, float, list[Path]]:
    """``calibrateCamera`` on the views in ``found``, again without the views that fit
    much worse than the rest until none does: a corner the detector put on the wrong
    spot spoils the whole fit. Returns K, the distortion, the RMS error and the views kept.

    Radial distortion k1, k2 only: k3 helps wide lenses alone and tangential terms are
    tiny on today's lenses, and both over-fit a few views.
    """
    import cv2

    views = list(found)
    while True:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            [obj] * len(views),
            [found[f].astype(np.float32) for f in views],
            size,
            None,
            None,
            flags=cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
        )
        errs = np.array(
            [
                _reprojection_rms(obj, found[f], r, t, K, dist)
                for f, r, t in zip(views, rvecs, tvecs, strict=True)
            ]
        )
        bad = errs > max(OUTLIER_FACTOR * float(np.median(errs)), OUTLIER_FLOOR_PX)
        if not bad.any() or bad.sum() >= len(views) - 2:
            return K, dist, float(rms), views
        views = [f for f, b in zip(views, bad, strict=True) if not b]


def calibrate_camera(
    name: str,
    files: Sequence[Path],
    board: Board,
    world_image: Path,
    T_world_board: np.ndarray,
    min_views: int = MIN_VIEWS,
) -> CameraCalibration:
    """Calibrate one camera from its board views.

    Parameters
    ----------
    name : str
    files : sequence of Path
        The camera's board images (one size).
    board : Board
    world_image : Path
        One of ``files``: the view of the board lying in its world pose.
    T_world_board : array, (4, 4)
        The board frame's pose in the world frame.
    min_views : int
        Fewest views with the whole board found.

    Raises
    ------
    InputError
        Images of different sizes, the board found in fewer than ``min_views`` images, or
        not found in ``world_image``.
    """
    import cv2

    size, found = _detect(files, board)
    folder = files[0].parent
    if len(found) < min_views:
        raise InputError(
            folder,
            f"camera {name!r}: the {board.cols}x{board.rows} board was found in {len(found)} "
            f"of {len(files)} images; need at least {min_views} views",
        )
    if world_image not in found:
        raise InputError(
            world_image,
            f"camera {name!r}: the board is not found in the world view (it must show the "
            "whole board lying still where every camera sees it)",
        )
    obj = board.object_points.astype(np.float32)
    K, dist, rms, views = _calibrate_views(found, obj, size)
    if len(views) < min_views:
        raise InputError(
            folder,
            f"camera {name!r}: {len(found) - len(views)} of the {len(found)} views with the "
            f"board do not fit the others; {len(views)} left, need at least {min_views}",
        )
    dist = np.asarray(dist, np.float64).ravel()[:5]
    img = found[world_image]
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise InputError(world_image, f"camera {name!r}: no board pose fits the world view")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    world_rms = _reprojection_rms(obj, img, rvec, tvec, K, dist)
    R_cb = cv2.Rodrigues(rvec)[0]
    t_cb = tvec.ravel()
    # x_cam = R_cb x_board + t_cb and x_board = R_wb^T (x_world - p_wb)
    R_wb, p_wb = T_world_board[:3, :3], T_world_board[:3, 3]
    R = R_cb @ R_wb.T
    t = t_cb - R @ p_wb
    cam = PinholeCamera(name, K, R, t, size[0], size[1], tuple(dist.tolist()))
    return CameraCalibration(
        cam, float(rms), len(views), len(found), len(files), world_image, world_rms
    )


def calibrate_cameras(
    folders: Mapping[str, str | os.PathLike],
    board: Board,
    board_pose: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    world_images: Mapping[str, str | os.PathLike] | None = None,
    min_views: int = MIN_VIEWS,
) -> dict[str, CameraCalibration]:
    """Calibrate every camera into one world frame.

    Parameters
    ----------
    folders : mapping camera -> folder
        Each camera's board images.
    board : Board
    board_pose : (x, y, z, yaw)
        The board's origin in the world (metres) and its turn about the world's z
        (degrees) in the world views.
    world_images : mapping camera -> image, optional
        Each camera's world view; default the first image of its folder by name.

    Raises
    ------
    InputError
        See :func:`calibrate_camera`; also a world image that is not in its folder.
    """
    if len(folders) < 2:
        raise InputError("--images", f"give at least two cameras, got {sorted(folders)}")
    world_images = dict(world_images or {})
    unknown = sorted(set(world_images) - set(folders))
    if unknown:
        raise InputError("--world", f"camera {unknown[0]!r} has no --images folder")
    T = world_from_board(*board_pose)
    listed = {c: board_images(f) for c, f in folders.items()}
    out = {}
    for cam, files in listed.items():
        if cam in world_images:
            w = Path(world_images[cam])
            match = [f for f in files if f.resolve() == w.resolve()]
            if not match:
                raise InputError(w, f"camera {cam!r}: the world view must be one of its images")
            w = match[0]
        else:
            w = files[0]
        out[cam] = calibrate_camera(cam, files, board, w, T, min_views)
    return out
