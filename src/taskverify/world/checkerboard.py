"""Checkerboard views rendered in the simulated cell: what a user records to calibrate.

:func:`record_calibration` puts a printed board (:class:`~taskverify.calibration.board.Board`,
a textured single-sided quad) in front of each camera at varied distances and tilts, then
lays it flat on the table where every camera sees it (the *world view*). It writes::

    DIR/calibration/<task>/<camera>/000-world.png   the world view (sorts first)
    DIR/calibration/<task>/<camera>/NNN.png         the camera's own views
    DIR/calibration/<task>/truth.json               the board's world pose and the true cameras

so that ``taskverify calibrate`` can be run on the images and its result compared with the
simulator's cameras. The object and the target are not in the scene.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.calibration.board import Board, find_corners
from taskverify.dataset.io import write_image, write_json
from taskverify.dataset.workspace import Workspace
from taskverify.errors import InputError
from taskverify.geometry.camera import PinholeCamera
from taskverify.tasks.spec import TaskSpec

MARGIN_PX = 10  # the whole board (with its white margin) this far inside every view
WORLD_BOARD_Z = 0.001  # the printed board's face above the table top, metres
SUPERSAMPLE = 2  # rendered at twice the size and area-averaged (see PyBulletWorld.render_camera)
HELD_CLEARANCE = 0.02  # a board held up in a camera's view stays this far above the table


@dataclass(frozen=True)
class CalibrationRecording:
    """What :func:`record_calibration` wrote."""

    folder: Path
    views: int  # per camera, the world view included
    board_pose: tuple[float, float, float, float]  # x, y, z (m), yaw (degrees)


def _inside(cam: PinholeCamera, corners_world: np.ndarray) -> bool:
    uv, z = cam.project(corners_world, return_depth=True)
    if not np.all(z > 0.05) or not np.all(np.isfinite(uv)):
        return False
    lo, hi = MARGIN_PX, np.array(cam.size) - 1 - MARGIN_PX
    return bool(np.all(uv >= lo) and np.all(uv <= hi))


def _facing(cam: PinholeCamera, T: np.ndarray, min_cos: float) -> bool:
    """The board's face (its +z) turned toward the camera by at least ``min_cos``."""
    to_cam = cam.center - T[:3, 3]
    return float(T[:3, 2] @ to_cam / np.linalg.norm(to_cam)) >= min_cos


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _board_extent(board: Board, margin: int) -> np.ndarray:
    """The printed sheet's corners (margin included) in the board frame, (4, 3)."""
    s, m = board.square, margin
    x0, y0 = -(1 + m) * s, -(1 + m) * s
    x1, y1 = (board.cols + m) * s, (board.rows + m) * s
    return np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float)


def _view_pose(
    cam: PinholeCamera, sheet: np.ndarray, rng: np.random.Generator, max_tilt_deg: float
) -> np.ndarray:
    """A board pose filling part of ``cam``'s view, tilted up to ``max_tilt_deg``."""
    centre = sheet.mean(axis=0)
    for _ in range(500):
        depth = rng.uniform(0.25, 0.8)
        pixel = np.array(cam.size, float) * rng.uniform(0.3, 0.7, size=2)
        point = cam.backproject(pixel, depth)
        # face the camera (board z toward it), then tilt and spin
        z = cam.center - point
        z /= np.linalg.norm(z)
        x = np.cross(cam.R[1], z)  # roughly the image's right
        x /= np.linalg.norm(x)
        R0 = np.stack([x, np.cross(z, x), z], axis=1)
        tilt = Rotation.from_rotvec(
            np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg)) * np.array([1.0, 0, 0])
        ) * Rotation.from_rotvec(
            np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg)) * np.array([0, 1.0, 0])
        )
        spin = Rotation.from_rotvec(np.radians(rng.uniform(-30, 30)) * np.array([0, 0, 1.0]))
        R = R0 @ (tilt * spin).as_matrix()
        T = _pose(R, point - R @ centre)
        world = sheet @ R.T + T[:3, 3]
        if world[:, 2].min() > HELD_CLEARANCE and _inside(cam, world) and _facing(cam, T, 0.4):
            return T
    raise InputError(None, f"camera {cam.name!r}: no board pose fits its view")


def _world_poses(
    spec: TaskSpec, cams: dict[str, PinholeCamera], sheet: np.ndarray, rng: np.random.Generator
):
    """Candidate poses of the board lying flat on the table near the target, each seen
    whole by every camera: ``(T, (x, y, z, yaw_deg))``."""
    centre = sheet.mean(axis=0)
    tx, ty = spec.target_position
    for _ in range(2000):
        yaw = rng.uniform(-25.0, 25.0)
        R = Rotation.from_euler("z", yaw, degrees=True).as_matrix()
        c = np.array([tx + rng.uniform(-0.04, 0.04), ty + rng.uniform(-0.04, 0.04), 0.0])
        p = c - R @ np.array([centre[0], centre[1], 0.0])
        p[2] = WORLD_BOARD_Z
        T = _pose(R, p)
        world = sheet @ R.T + p
        if all(_inside(cam, world) and _facing(cam, T, 0.2) for cam in cams.values()):
            yield T, (float(p[0]), float(p[1]), float(p[2]), float(yaw))


def record_calibration(
    ws: Workspace,
    spec: TaskSpec,
    board: Board,
    views: int = 12,
    seed: int = 0,
    max_tilt_deg: float = 35.0,
) -> CalibrationRecording:
    """Render checkerboard views for every camera of ``spec`` into ``ws``.

    Parameters
    ----------
    ws : Workspace
    spec : TaskSpec
        A task with the simulator's camera fields.
    board : Board
    views : int
        Views per camera besides the world view.
    seed : int
        Seeds the board poses and the sensor noise.
    max_tilt_deg : float
        Largest tilt of the board away from facing the camera, about each of its axes.

    The held views' poses are chosen before anything is written (InputError where the
    board cannot fit a view); the world view is laid down again until every camera finds
    the board in it. The folder replaces an earlier one only once it is complete.
    """
    from taskverify.world.sim import PyBulletWorld

    if views < 1:
        raise InputError("--views", f"must be at least 1, got {views}")
    rng = np.random.default_rng([seed, 0xCA1])
    margin = 1
    sheet = _board_extent(board, margin)
    final = ws.root / "calibration" / spec.name
    partial = final.with_name(final.name + ".partial")
    with PyBulletWorld(spec, robot=False) as world:
        cams = world.cameras
        held = {c: [_view_pose(cam, sheet, rng, max_tilt_deg) for _ in range(views)]
                for c, cam in cams.items()}  # fmt: skip
        quad = world.add_picture(
            "checkerboard", board.image(48, margin), sheet[0], sheet[1] - sheet[0],
            sheet[3] - sheet[0],
        )  # fmt: skip
        world.seed_sensor([seed, 0xCA2])

        def shot(T: np.ndarray, cam: PinholeCamera) -> np.ndarray:
            q = Rotation.from_matrix(T[:3, :3]).as_quat()
            world.client.resetBasePositionAndOrientation(quad, T[:3, 3].tolist(), q.tolist())
            return world.render_camera(cam, supersample=SUPERSAMPLE)

        # the world view: lay the board down again until every camera finds it, as a user would
        world_view = None
        for k, (T, pose) in enumerate(_world_poses(spec, cams, sheet, rng)):
            frames = {c: shot(T, cam) for c, cam in cams.items()}
            if all(find_corners(f, board) is not None for f in frames.values()):
                world_view = frames, pose
                break
            if k >= 20:
                break
        if world_view is None:
            raise InputError(
                spec.source or spec.name,
                "no flat board pose on the table is found by every camera; use a larger --square",
            )
        frames, board_pose = world_view
        if partial.exists():
            shutil.rmtree(partial)
        for cam_name, cam in cams.items():
            folder = partial / cam_name
            folder.mkdir(parents=True)
            write_image(folder / "000-world.png", frames[cam_name])
            for k, T in enumerate(held[cam_name], start=1):
                write_image(folder / f"{k:03d}.png", shot(T, cam))
    write_json(
        partial / "truth.json",
        {
            "board": {"cols": board.cols, "rows": board.rows, "square": board.square},
            "board_pose": list(board_pose),
            "cameras": {n: c.to_dict() for n, c in cams.items()},
        },
    )
    if final.exists():
        old = final.with_name(final.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        os.replace(final, old)
        os.replace(partial, final)
        shutil.rmtree(old)
    else:
        os.replace(partial, final)
    return CalibrationRecording(final, views + 1, board_pose)
