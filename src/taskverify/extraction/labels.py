"""The user's annotation as extraction reads it: the parts' label masks in a model view,
and where each part's labelled centre lies."""

from __future__ import annotations

import numpy as np

from taskverify.config import ExtractConfig
from taskverify.dataset import Episode
from taskverify.errors import InputError
from taskverify.geometry.hull import hull_centroid

ROLES = ("object", "target")


def label_masks(ep: Episode, camera: str, index: int = 0) -> dict[str, np.ndarray]:
    """The annotation of frame ``index`` in ``camera``: role -> (H, W) bool mask.

    The frame's label mask split by the episode's ``mask_labels`` (default object 1,
    target 2). InputError where the frame has no mask or a role has no label value.
    """
    mask = ep.mask(index, camera)
    if mask is None:
        raise InputError(
            ep.path,
            f"frame {index} has no mask for camera {camera!r}: the model view needs the "
            "parts' masks (draw them, or use taskverify.extraction.mask_from_box)",
            f"frames[{index}].masks.{camera}",
        )
    labels = ep.meta.get("mask_labels") or {"object": 1, "target": 2}
    out = {}
    for role in ROLES:
        if role not in labels:
            raise InputError(ep.path, f"no label value for {role!r}", "mask_labels")
        out[role] = mask == int(labels[role])
    return out


def labelled_centres(
    cameras: dict, masks: dict[str, dict[str, np.ndarray]], cfg: ExtractConfig
) -> dict[tuple[str, str], np.ndarray]:
    """The held object's labelled centre in each model view, ``(camera, "object") -> (x, y)``.

    With ``cfg.labelled_centre == "hull"``: the projection of the centroid of the object's
    visual hull in all the cameras (:func:`taskverify.geometry.hull.hull_centroid`), one
    3-D point of the part for every camera. The hand hides part of the held object and
    each camera sees other faces of it, so its mask centroids are images of different
    points of it, and the cameras' rays through them do not meet.

    Parameters
    ----------
    cameras : dict name -> PinholeCamera
    masks : dict camera -> {"object": (H, W) bool, "target": (H, W) bool}
        The parts' label masks in each camera's model view.
    cfg : ExtractConfig

    Returns
    -------
    dict (camera, role) -> array (2,), pixels
        Absent (each mask's own centroid, the default of :func:`learn_model`, is used) for
        the target, which rests whole in view, for ``"mask"``, and where the masks carve no
        hull or its centre falls outside an image.
    """
    cams = list(masks)
    views = [cameras[c] for c in cams]
    points: dict[str, np.ndarray | None] = {}
    if cfg.labelled_centre == "hull":
        points["object"] = hull_centroid(views, [masks[c]["object"] for c in cams])
    out = {}
    for role, X in points.items():
        if X is None:
            continue
        uv = {c: np.asarray(cameras[c].project(X), float) for c in cams}
        if all(np.all(np.isfinite(p)) and cameras[c].in_image(p) for c, p in uv.items()):
            out.update({(c, role): p for c, p in uv.items()})
    return out
