"""Ground truth per frame from the true poses and the rendered label masks (pure NumPy).

For each camera and each part (object, target):

* ``x, y``: the projection, with the camera that rendered the frame, of the part's labelled
  3-D centre (:mod:`taskverify.world.shapes`), in pixels, whether or not it is occluded;
* ``theta``: the image angle of the part's principal axis at that centre
  (:meth:`PinholeCamera.inplane_angle`), wrapped with the task's ``symmetry_order``;
* ``box``: the ``xyxy`` box enclosing the part's visible pixels in the label mask. Pixel
  ``(i, j)`` covers ``[i - 0.5, i + 0.5] x [j - 0.5, j + 0.5]`` (integer coordinates at pixel
  centres), so the box is ``[min_x - 0.5, min_y - 0.5, max_x + 0.5, max_y + 0.5]``; None when
  no pixel is visible;
* ``visible_fraction``: visible pixels over the pixels of the part's unoccluded silhouette
  (rasterised analytically from its solids, including any part of it outside the image);
* ``visible``: at least :data:`MIN_VISIBLE_PIXELS` pixels and :data:`MIN_VISIBLE_FRACTION`.

``success`` per camera holds the box of the union of the object and target masks when the
task is done (and None otherwise).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from taskverify.geometry.angles import wrap_to_symmetry
from taskverify.geometry.camera import PinholeCamera
from taskverify.types import Pose3D
from taskverify.world.shapes import PartGeometry, primitive_hull_points

MASK_LABELS = {"object": 1, "target": 2, "hand": 3, "robot": 4, "clutter": 5, "marker": 6}
MIN_VISIBLE_PIXELS = 20
MIN_VISIBLE_FRACTION = 0.15


def mask_box(mask: np.ndarray) -> list[float] | None:
    """``xyxy`` box enclosing the True pixels of ``mask`` (H, W), or None if there are none."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return [
        float(cols[0]) - 0.5,
        float(rows[0]) - 0.5,
        float(cols[-1]) + 0.5,
        float(rows[-1]) + 0.5,
    ]


def silhouette_area(
    camera: PinholeCamera, geometry: PartGeometry, pose: Pose3D, supersample: int = 4
) -> float:
    """Pixels covered by the part's unoccluded silhouette, counting those outside the image.

    Each solid's convex hull is projected and filled on a ``supersample``-times finer
    canvas covering the silhouette's bounding box; a solid partly behind the camera counts
    as covering nothing. Returns a (fractional) pixel count.
    """
    import cv2

    m = pose.matrix()
    hulls = []
    for prim in geometry.primitives:
        pts = primitive_hull_points(prim) @ m[:3, :3].T + m[:3, 3]
        uv, z = camera.project(pts, return_depth=True)
        if np.all(z > 1e-3):
            hulls.append(uv)
    if not hulls:
        return 0.0
    allpts = np.concatenate(hulls)
    lo = np.floor(allpts.min(axis=0)) - 1
    hi = np.ceil(allpts.max(axis=0)) + 1
    s = supersample
    while s > 1 and np.prod((hi - lo) * s) > 4e6:
        s //= 2
    w, h = (int(v) for v in (hi - lo) * s)
    canvas = np.zeros((h, w), np.uint8)
    for uv in hulls:
        fine = (uv - lo + 0.5) * s - 0.5  # pixel-centre coordinates on the fine canvas
        hull = cv2.convexHull(np.round(fine * 16).astype(np.int32))
        cv2.fillConvexPoly(canvas, hull, 1, lineType=cv2.LINE_8, shift=4)
    return float(canvas.sum()) / (s * s)


def part_view(
    camera: PinholeCamera,
    geometry: PartGeometry,
    pose: Pose3D,
    mask: np.ndarray,
    symmetry_order: int,
) -> dict[str, Any]:
    """Truth of one part in one camera (see the module docstring)."""
    m = pose.matrix()
    centre = m[:3, :3] @ np.asarray(geometry.centre) + m[:3, 3]
    axis = m[:3, :3] @ np.asarray(geometry.axis)
    uv = camera.project(centre)
    theta = float(wrap_to_symmetry(float(camera.inplane_angle(centre, axis)), symmetry_order))
    n_visible = int(mask.sum())
    full = silhouette_area(camera, geometry, pose)
    fraction = 0.0 if full == 0 else float(min(1.0, n_visible / full))
    ok = bool(np.all(np.isfinite(uv)))
    return {
        "x": float(uv[0]) if ok else None,
        "y": float(uv[1]) if ok else None,
        "theta": theta if ok else None,
        "box": mask_box(mask),
        "visible": bool(n_visible >= MIN_VISIBLE_PIXELS and fraction >= MIN_VISIBLE_FRACTION),
        "visible_fraction": round(fraction, 4),
        "pixels": n_visible,
    }


def frame_truth(
    cameras: dict[str, PinholeCamera],
    labels: dict[str, np.ndarray],
    object_geometry: PartGeometry,
    object_pose: Pose3D,
    target_geometry: PartGeometry,
    target_pose: Pose3D,
    success: bool,
    phase: float | None,
    symmetry_order: int,
) -> dict[str, Any]:
    """The ``truth`` dict of one frame (format in :mod:`taskverify.dataset.episode`).

    Parameters
    ----------
    cameras : dict name -> PinholeCamera
        The cameras that *rendered* the frame (not the nominal calibration when a camera
        was bumped).
    labels : dict name -> (H, W) uint8
        Label masks with values of :data:`MASK_LABELS`.
    """
    views: dict[str, Any] = {}
    for name, cam in cameras.items():
        lab = labels[name]
        obj_mask = lab == MASK_LABELS["object"]
        tgt_mask = lab == MASK_LABELS["target"]
        o = part_view(cam, object_geometry, object_pose, obj_mask, symmetry_order)
        t = part_view(cam, target_geometry, target_pose, tgt_mask, symmetry_order)
        if success:
            s = {
                "box": mask_box(obj_mask | tgt_mask),
                "visible": bool(o["visible"] or t["visible"]),
            }
        else:
            s = {"box": None, "visible": False}
        views[name] = {"object": o, "target": t, "success": s}
    return {
        "object_pose": object_pose.to_dict(),
        "target_pose": target_pose.to_dict(),
        "success": bool(success),
        "phase": None if phase is None else float(np.clip(phase, 0.0, 1.0)),
        "views": views,
    }
