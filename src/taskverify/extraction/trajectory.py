"""From per-camera image poses to 3-D trajectories of the object relative to the target.

Pure NumPy on top of :mod:`taskverify.geometry`:

* a part's 3-D position per frame is that of its anchor (:func:`anchor_track`), one 3-D
  point of the part whose image every camera follows, triangulated
  (:func:`taskverify.geometry.triangulate`) from the cameras that found the part; a point
  whose RMS reprojection error exceeds a bound is rejected (the cameras disagree: one of
  them found something else), and so is a point that jumps away from its neighbours;
* a part's 3-D principal axis is the intersection of the planes that each camera's image
  axis line spans with its optical centre; its yaw is defined while it is not close to
  vertical;
* the phase ``k`` of frame ``i`` is its time, normalised to ``[0, 1]`` over the episode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from taskverify.geometry.angles import wrap_to_symmetry
from taskverify.geometry.camera import PinholeCamera
from taskverify.geometry.triangulate import triangulate


def anchor_point(cameras: Sequence[PinholeCamera], centres0: np.ndarray) -> np.ndarray:
    """The 3-D point the model views' labelled centres agree on best (least squares), (3,)."""
    return np.asarray(triangulate(cameras, centres0), float)


def anchor_track(
    cameras: Sequence[PinholeCamera], models: Sequence, poses: np.ndarray
) -> np.ndarray:
    """Image track, in every camera, of one 3-D point of the part: its anchor.

    A part labelled by its model-view mask centroids (the target) is, in each camera, the
    image of a *different* 3-D point wherever the masks are not the projections of the whole
    part (a hand covering part of it, the image border cutting it): triangulating those
    would give points the cameras disagree on. The anchor ``X0`` is instead the point the
    model views' centres agree on best (for the held object, labelled by the images of its
    visual hull's centroid, that point itself); it is projected into each model view and
    carried, frame by frame, by that camera's estimated image transform (which follows the
    part's rotation and foreshortening too), so that all cameras track the image of the same
    point of the part, and the triangulation's reprojection error says how well they agree.

    Parameters
    ----------
    cameras : sequence of PinholeCamera, length C
    models : sequence of AppearanceModel, length C
        The part's model in each camera.
    poses : array (C, T, 6)
        The part's estimated pose per camera and frame (NaN where lost).

    Returns
    -------
    pixels : array (C, T, 2)
        The anchor's image per camera and frame (NaN where lost).
    """
    anchor = Anchor(cameras, models)
    out = np.full((*poses.shape[:2], 2), np.nan)
    for i in range(poses.shape[1]):
        out[:, i] = anchor.pixels(poses[:, i])
    return out


class Anchor:
    """A part's anchor (see :func:`anchor_track`), frame by frame.

    Parameters
    ----------
    cameras : sequence of PinholeCamera, length C
    models : sequence of AppearanceModel, length C
        The part's model in each camera (learned in the same frame, the model view).
    """

    def __init__(self, cameras: Sequence[PinholeCamera], models: Sequence):
        self.cameras = list(cameras)
        self.models = list(models)
        self.point = anchor_point(self.cameras, np.stack([m.center for m in self.models]))
        self.offsets = [
            cam.project(self.point) - m.center
            for cam, m in zip(self.cameras, self.models, strict=True)
        ]

    def pixels(self, poses: np.ndarray) -> np.ndarray:
        """The anchor's image (C, 2) in one frame, from its poses (C, 6) (NaN where lost)."""
        out = np.full((len(self.cameras), 2), np.nan)
        for c, (model, q0) in enumerate(zip(self.models, self.offsets, strict=True)):
            if np.all(np.isfinite(poses[c])):
                out[c] = model.linear_map(poses[c]) @ q0 + poses[c][:2]
        return out


def triangulate_track(
    cameras: Sequence[PinholeCamera], pixels: np.ndarray, max_error_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate a part's centre in every frame, rejecting inconsistent views.

    Parameters
    ----------
    cameras : sequence of PinholeCamera, length C >= 2
    pixels : array (C, T, 2)
        Image centre per camera and frame, pixels; NaN where the camera lost the part.
    max_error_px : float
        Largest accepted RMS reprojection error, pixels.

    Returns
    -------
    points : array (T, 3)
        Metres, world frame; NaN where fewer than two cameras saw the part or the views
        disagree by more than ``max_error_px``.
    error : array (T,)
        RMS reprojection error, pixels (NaN where not triangulated).
    """
    pts, err = triangulate(cameras, pixels, return_error=True)
    pts = np.atleast_2d(pts)
    err = np.atleast_1d(np.asarray(err, float))
    bad = ~np.isfinite(err) | (err > max_error_px)
    pts = pts.copy()
    pts[bad] = np.nan
    err = np.where(np.isfinite(pts[:, 0]), err, np.nan)
    return pts, err


def reject_jumps(points: np.ndarray, max_jump_m: float, window: int = 2) -> np.ndarray:
    """NaN out points farther than ``max_jump_m`` from where their neighbours put them.

    Each pair of valid neighbours within ``window`` frames (the point itself excluded)
    predicts the point by linear inter- or extrapolation in the frame index; the
    prediction is the component-wise median over the pairs, so one bad neighbour does
    not hide a jump, and steady motion (also at the ends of the track) is not one.

    Parameters
    ----------
    points : array (T, 3), metres (NaN = missing)
    max_jump_m : float
    window : int
        Neighbours on each side considered.

    Returns
    -------
    points : array (T, 3), a copy with the outliers NaN.
    """
    out = points.copy()
    T = len(points)
    valid = np.all(np.isfinite(points), axis=1)
    for i in range(T):
        if not valid[i]:
            continue
        nb = [j for j in range(max(0, i - window), min(T, i + window + 1)) if j != i and valid[j]]
        preds = [
            points[j] + (points[k] - points[j]) * (i - j) / (k - j)
            for a, j in enumerate(nb)
            for k in nb[a + 1 :]
        ]
        if len(preds) < 2:
            continue
        if np.linalg.norm(points[i] - np.median(preds, axis=0)) > max_jump_m:
            out[i] = np.nan
    return out


def axis_direction(
    cameras: Sequence[PinholeCamera],
    centers: np.ndarray,
    thetas: np.ndarray,
    min_sin: float = 0.2,
) -> np.ndarray | None:
    """3-D direction of a part's principal axis from its image axis in two or more cameras.

    In each camera, the image line through ``centers[c]`` at angle ``thetas[c]`` and the
    camera's optical centre span a plane containing the 3-D axis; the axis is the common
    direction of those planes (the smallest singular vector of their normals).

    Parameters
    ----------
    cameras : sequence of PinholeCamera, length C
    centers : array (C, 2), pixels (NaN rows are skipped)
    thetas : array (C,), radians
    min_sin : float
        Planes closer to parallel than this (sine of the angle between them) do not fix
        a direction: returns None.

    Returns
    -------
    direction : array (3,) unit, oriented to project along ``+theta`` in the first
        camera used, or None.
    """
    normals = []
    used = []
    for cam, c, th in zip(cameras, centers, thetas, strict=True):
        if not (np.all(np.isfinite(c)) and np.isfinite(th)):
            continue
        d = np.array([math.cos(th), math.sin(th)])
        rays = cam.ray_directions(np.stack([c, c + 10.0 * d]))
        n = np.cross(rays[0], rays[1])
        normals.append(n / np.linalg.norm(n))
        used.append((cam, c, d))
    if len(normals) < 2:
        return None
    N = np.stack(normals)
    _, sv, vt = np.linalg.svd(N)
    if sv[-2] < min_sin:  # all planes nearly the same: the axis is not fixed
        return None
    v = vt[-1]
    cam, c, d = used[0]
    origin = cam.backproject(c[None], 1.0)[0]
    uv = cam.project(np.stack([origin, origin + 0.01 * v]))
    if np.dot(uv[1] - uv[0], d) < 0:
        v = -v
    return v / np.linalg.norm(v)


def axis_yaw(direction: np.ndarray | None, max_elevation: float = math.radians(60.0)):
    """Yaw (radians, about world z, from +x) of a 3-D axis, or None when near vertical."""
    if direction is None:
        return None
    elev = math.asin(min(1.0, abs(float(direction[2]))))
    if elev > max_elevation:
        return None
    return math.atan2(float(direction[1]), float(direction[0]))


def relative_yaw(yaw_object, yaw_target, order: int):
    """Object yaw minus target yaw, wrapped to the symmetry period; None if either is."""
    if yaw_object is None or yaw_target is None:
        return None
    return float(wrap_to_symmetry(yaw_object - yaw_target, order))


def phases(times: Sequence[float]) -> np.ndarray:
    """Phase ``k`` in [0, 1] of each frame: its time normalised over the episode, (T,)."""
    t = np.asarray(times, float)
    span = t[-1] - t[0] if len(t) > 1 else 0.0
    if span <= 0:
        return np.linspace(0.0, 1.0, len(t)) if len(t) > 1 else np.zeros(len(t))
    return np.clip((t - t[0]) / span, 0.0, 1.0)
