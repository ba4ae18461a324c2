"""The centre of a part seen in two or more calibrated views: its visual hull's centroid.

A mask's centroid is, in each camera, the image of a *different* 3-D point (each camera
sees other faces of the part, and a hand hides other parts of it), so the rays through the
centroids meet near none of them, and their least-squares point can sit a centimetre or
more from the part (a plier held across its handles). The visual hull, the set of points
whose image falls inside every mask, is one 3-D region for all cameras; its centroid is a
single point of the part that every camera can then be labelled with (its projection).

Voxel carving is written here because no library at hand does it for a few arbitrary
pinhole cameras and boolean masks (OpenCV and scikit-image have no visual hull; Open3D's
carving needs depth images or its own camera types), and it is a few vectorised NumPy lines:
a coarse grid around a first guess, then a finer one over what the coarse grid kept.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from taskverify.geometry.camera import PinholeCamera
from taskverify.geometry.triangulate import triangulate


def _inside_all(cameras: Sequence[PinholeCamera], masks: Sequence[np.ndarray], points):
    keep = np.ones(len(points), bool)
    for cam, m in zip(cameras, masks, strict=True):
        uv = cam.project(points)
        ok = np.all(np.isfinite(uv), axis=1)
        u = np.zeros(len(points), int)
        v = np.zeros(len(points), int)
        u[ok] = np.round(uv[ok, 0]).astype(int)
        v[ok] = np.round(uv[ok, 1]).astype(int)
        ok &= (u >= 0) & (u < m.shape[1]) & (v >= 0) & (v < m.shape[0])
        hit = np.zeros(len(points), bool)
        hit[ok] = m[v[ok], u[ok]]
        keep &= hit
    return keep


def hull_centroid(
    cameras: Sequence[PinholeCamera],
    masks: Sequence[np.ndarray],
    coarse: int = 64,
    fine: int = 96,
    min_voxels: int = 20,
) -> np.ndarray | None:
    """Centroid (3,) of the visual hull of ``masks`` (:func:`visual_hull`), or None where
    there is none."""
    kept = visual_hull(cameras, masks, coarse, fine, min_voxels)
    return None if kept is None else kept.mean(0)


def principal_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid (3,), principal axes (3, 3: rows, longest first) and extents (3,) of a point
    set (N, 3): the range of the points along each axis."""
    c = points.mean(0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    t = (points - c) @ vt.T
    return c, vt, t.max(0) - t.min(0)


def axis_centre(points: np.ndarray, trim: float = 0.05) -> np.ndarray:
    """The centroid (3,) of ``points`` moved along their longest axis to the middle of
    their extent there, between the ``trim`` and ``1 - trim`` quantiles: for a long part's
    hull, whose carving by two views leaves phantom volume along the part's length (its
    supports seen against its bar), the middle between its ends, which both views see;
    the trim sets aside the thin phantom tips beyond them."""
    c, axes, _ = principal_axes(points)
    lo, hi = np.quantile((points - c) @ axes[0], [trim, 1.0 - trim])
    return c + axes[0] * 0.5 * (lo + hi)


def visual_hull(
    cameras: Sequence[PinholeCamera],
    masks: Sequence[np.ndarray],
    coarse: int = 64,
    fine: int = 96,
    min_voxels: int = 20,
) -> np.ndarray | None:
    """The grid points (N, 3) inside every mask (the visual hull), or None where there
    are too few.

    Parameters
    ----------
    cameras : sequence of PinholeCamera, length C >= 2
    masks : sequence of bool arrays (H, W), one per camera
        The part's pixels in each camera's image.
    coarse, fine : int
        Grid points per axis of the two passes: the first over a cube around the point the
        mask centroids' rays agree on best, as wide as the part looks there; the second
        over the box of what the first kept.
    min_voxels : int
        Fewer kept points than this in either pass means the masks do not agree on a region
        (a wrong mask, a wrong calibration): None.

    Returns
    -------
    array (N, 3) or None
        Metres, world frame: the fine pass's points.
    """
    if len(cameras) < 2 or len(cameras) != len(masks):
        return None
    ms = [np.asarray(m, bool) for m in masks]
    if any(not m.any() for m in ms):
        return None
    cents = np.array([[np.nonzero(m)[1].mean(), np.nonzero(m)[0].mean()] for m in ms])
    start = np.asarray(triangulate(list(cameras), cents[:, None, :]), float)[0]
    if not np.all(np.isfinite(start)):
        return None
    size = 0.0
    for cam, m in zip(cameras, ms, strict=True):
        ys, xs = np.nonzero(m)
        _, depth = cam.project(start[None], return_depth=True)
        if not depth[0] > 0:
            return None
        corners = np.array([[xs.min(), ys.min()], [xs.max() + 1, ys.max() + 1]], float)
        ends = cam.backproject(corners, np.full(2, depth[0]))
        size = max(size, float(np.linalg.norm(ends[1] - ends[0])))
    lo, hi = start - 0.75 * size, start + 0.75 * size
    for n in (coarse, fine):
        axes = [np.linspace(lo[i], hi[i], n) for i in range(3)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        kept = pts[_inside_all(cameras, ms, pts)]
        if len(kept) < min_voxels:
            return None
        step = np.array([a[1] - a[0] for a in axes])
        lo, hi = kept.min(0) - step, kept.max(0) + step
    return kept
