"""The visual hull's centroid: one 3-D point of a part for all cameras."""

import cv2
import numpy as np

from taskverify.geometry import PinholeCamera, triangulate
from taskverify.geometry.hull import axis_centre, hull_centroid, principal_axes, visual_hull

CAMS = [
    PinholeCamera.look_at("base", [0.10, -0.35, 0.50], [0.60, 0.0, 0.05]),
    PinholeCamera.look_at("side", [0.75, 0.55, 0.40], [0.60, 0.0, 0.05]),
]


def box_corners(centre, size, yaw=0.0):
    s = np.asarray(size, float) / 2
    c, n = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -n, 0], [n, c, 0], [0, 0, 1]])
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * s
    return corners @ R.T + np.asarray(centre, float)


def silhouette(cam, corners):
    m = np.zeros((cam.height, cam.width), np.uint8)
    uv = cam.project(corners)
    cv2.fillConvexPoly(m, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
    return m.astype(bool)


def test_the_centroid_of_a_box_seen_by_two_cameras_is_its_centre():
    for centre, size, yaw in [
        ([0.60, 0.02, 0.10], [0.04, 0.03, 0.08], 0.3),  # an upright peg
        ([0.55, -0.05, 0.03], [0.22, 0.012, 0.004], -0.6),  # a thin strip
    ]:
        corners = box_corners(centre, size, yaw)
        X = hull_centroid(CAMS, [silhouette(c, corners) for c in CAMS])
        assert X is not None
        # two views carve a hull a little larger than the box, symmetric enough here
        assert np.linalg.norm(X - centre) < 0.004


def test_the_hull_agrees_where_the_mask_centroids_do_not():
    # an L-shaped part (two boxes): each camera's mask centroid is the image of another
    # 3-D point; the hull centroid is one point inside the part's bounding box
    a = box_corners([0.60, 0.00, 0.10], [0.12, 0.02, 0.02])
    b = box_corners([0.65, 0.00, 0.06], [0.02, 0.02, 0.10])
    masks = [silhouette(c, a) | silhouette(c, b) for c in CAMS]
    X = hull_centroid(CAMS, masks)
    lo, hi = np.vstack([a, b]).min(0), np.vstack([a, b]).max(0)
    assert X is not None and np.all(X > lo - 0.003) and np.all(X < hi + 0.003)
    cents = np.array([[np.nonzero(m)[1].mean(), np.nonzero(m)[0].mean()] for m in masks])
    X_rays = np.asarray(triangulate(CAMS, cents[:, None, :]))[0]
    va, vb = 0.12 * 0.02 * 0.02, 0.02 * 0.02 * 0.10  # the volumes of the two boxes
    true = (va * np.array([0.60, 0.00, 0.10]) + vb * np.array([0.65, 0.00, 0.06])) / (va + vb)
    assert np.linalg.norm(X - true) < 0.006  # 4.5 mm: two views carve more than the part
    assert np.linalg.norm(X - true) < np.linalg.norm(X_rays - true)  # 7.5 mm


def test_no_hull_from_an_empty_mask_masks_that_do_not_meet_or_one_camera():
    corners = box_corners([0.60, 0.02, 0.10], [0.04, 0.03, 0.08])
    masks = [silhouette(c, corners) for c in CAMS]
    assert hull_centroid(CAMS, [masks[0], np.zeros_like(masks[1])]) is None
    far = np.zeros_like(masks[1])
    far[:40, :40] = True  # a mask in a corner that no ray through the first one reaches
    assert hull_centroid(CAMS, [masks[0], far]) is None
    assert hull_centroid(CAMS[:1], masks[:1]) is None


def _strip_on_supports(yaw):
    """Masks of a 22 cm bar on two 4 cm supports under its ends, and the bar's centre."""
    centre = np.array([0.60, 0.02, 0.044])
    d = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    solids = [box_corners(centre, (0.22, 0.012, 0.004), yaw)]
    for end in (-0.1, 0.1):
        solids.append(box_corners(centre + end * d - [0, 0, 0.022], (0.012, 0.03, 0.04), yaw))
    masks = [np.any([silhouette(c, s) for s in solids], axis=0) for c in CAMS]
    return masks, centre, d


def test_a_strips_hull_middle_is_near_its_centre():
    for yaw in (-0.5, 0.0, 0.4):
        masks, centre, along = _strip_on_supports(yaw)
        hull = visual_hull(CAMS, masks)
        _, axes, ext = principal_axes(hull)
        assert ext[0] > 2.5 * ext[1] and abs(axes[0] @ along) > 0.99  # long, along the bar
        p = axis_centre(hull)
        across = np.cross([0.0, 0.0, 1.0], along)
        assert abs((p - centre) @ along) < 0.004  # along the bar: the middle of its ends
        assert abs((p - centre) @ across) < 0.002


def test_a_target_keeps_its_mask_centroids_and_the_object_gets_its_hulls():
    from taskverify.config import ExtractConfig
    from taskverify.extraction.labels import labelled_centres

    cams = {c.name: c for c in CAMS}
    masks, _, _ = _strip_on_supports(0.3)
    obj = [silhouette(c, box_corners([0.55, -0.05, 0.15], (0.03, 0.03, 0.05))) for c in CAMS]
    roles = {c.name: {"object": o, "target": t} for c, o, t in zip(CAMS, obj, masks, strict=True)}
    out = labelled_centres(cams, roles, ExtractConfig())
    assert sorted(out) == [("base", "object"), ("side", "object")]
