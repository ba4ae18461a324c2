"""From per-camera image poses to 3-D trajectories of the object relative to the target.

Pure NumPy on top of :mod:`taskverify.geometry`:

* a part's 3-D centre per frame is its image centres in the cameras that found it,
  triangulated (:func:`taskverify.geometry.triangulate`); a point whose RMS reprojection
  error exceeds a bound is rejected (the cameras disagree: one of them found something
  else), and so is a point that jumps away from its temporal neighbours;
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


def anchored_cameras(
    cameras: Sequence[PinholeCamera], pixels0: np.ndarray
) -> tuple[list[PinholeCamera], np.ndarray]:
    """Cameras adjusted so that each one's labelled centre is one 3-D point of the part.

    A part's labelled centre (its model-view mask centroid) is, in each camera, the image
    of a *different* 3-D point whenever the masks differ from the projections of the
    part's centre, as they do when a hand covers part of it: triangulating them directly
    would give points that the cameras disagree on (and reject). Here ``X0`` is the
    least-squares point of the model-view centres, and camera ``c`` is taken to see the
    point ``P_c`` of its own ray closest to ``X0``: it is moved by ``-delta_c``, with
    ``delta_c = P_c - X0``, so that it sees ``X0 + t`` where the part has moved by ``t``.
    Triangulating with these cameras recovers ``X0`` carried by the part's translation,
    with a reprojection error that measures how well the cameras agree (the part's
    rotation in 3-D, which turns the offsets, is neglected).

    Parameters
    ----------
    cameras : sequence of PinholeCamera, length C >= 2
    pixels0 : array (C, 2)
        The labelled centre in each camera's model view, pixels.

    Returns
    -------
    cameras : list of PinholeCamera
        Same intrinsics and rotation, translation ``t + R @ delta_c``.
    X0 : array (3,)
        The anchor point, metres.
    """
    X0 = np.asarray(triangulate(cameras, pixels0), float)
    out = []
    for cam, uv in zip(cameras, pixels0, strict=True):
        d = cam.ray_directions(np.asarray(uv, float)[None])[0]
        c = cam.center
        delta = c + d * float(np.dot(X0 - c, d)) - X0
        out.append(cam.with_extrinsics(cam.R, cam.t + cam.R @ delta))
    return out, X0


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
