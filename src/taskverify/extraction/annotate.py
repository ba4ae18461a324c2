"""The annotation extraction needs: the label mask of a frame (frame 0 of each
demonstration, the first frame of a success capture) from a box drawn around each part,
refined by OpenCV's GrabCut, or from the user's own mask image.

The mask is written where extraction reads it (the episode's ``frames[i].masks[camera]``,
values ``mask_labels``: object 1, target 2) and a preview with each part outlined, so the
annotation can be looked at before anything is extracted from it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from taskverify.dataset import Episode, read_image, write_image, write_json
from taskverify.errors import InputError
from taskverify.extraction.model import mask_from_box

LABELS = {"object": 1, "target": 2}
COLORS = {"object": (230, 60, 60), "target": (40, 140, 255)}


def part_mask(image: np.ndarray, given: str, where: str) -> np.ndarray:
    """A part's mask (H, W) bool from ``"x0,y0,x1,y1"`` (GrabCut in that box) or a PNG
    file whose non-zero pixels are the part.

    Raises
    ------
    InputError
        Naming the option (``where``) or the mask file.
    """
    h, w = image.shape[:2]
    parts = given.split(",")
    if len(parts) == 4:
        try:
            box = [float(v) for v in parts]
        except ValueError:
            raise InputError(where, f"expected X0,Y0,X1,Y1 or a mask file, got {given!r}") from None
        try:
            return mask_from_box(image, box)
        except InputError as exc:
            raise InputError(where, exc.problem) from exc
    mask = read_image(given, grayscale=True, size=(w, h))
    if not mask.any():
        raise InputError(given, "the mask is empty (no non-zero pixel)")
    return mask > 0


def annotate(
    episode: str | os.PathLike,
    camera: str,
    *,
    object: str | None = None,
    target: str | None = None,
    frame: int = 0,
) -> dict[str, Path]:
    """Write the label mask of ``frame`` of ``camera`` and its preview.

    Parameters
    ----------
    episode : path
        An episode folder (``episode.json`` and its frames).
    camera : str
    object, target : str, optional
        Each a box ``"x0,y0,x1,y1"`` (pixels) or a mask PNG of the frame's size; at least
        one. For a success capture, the completed assembly can be given as ``object``.
    frame : int

    Returns
    -------
    dict with ``mask`` and ``preview`` paths.

    Raises
    ------
    InputError
        A bad episode, camera, frame, box or mask; nothing is written then.
    """
    ep = Episode.load(episode)
    if camera not in ep.cameras:
        raise InputError("--camera", f"unknown camera {camera!r}; the episode's are {ep.cameras}")
    if not 0 <= frame < len(ep):
        raise InputError("--frame", f"the episode has frames 0 to {len(ep) - 1}, got {frame}")
    if object is None and target is None:
        raise InputError("--object", "give the object's or the target's box or mask, or both")
    labels = dict(ep.meta.get("mask_labels") or LABELS)
    for role, value in LABELS.items():
        labels.setdefault(role, value)
    image = ep.image(frame, camera)
    masks = {
        role: part_mask(image, given, f"--{role}")
        for role, given in (("target", target), ("object", object))
        if given is not None
    }
    label = np.zeros(image.shape[:2], np.uint8)
    for role, m in masks.items():  # the object last: it lies in front of its target
        label[m] = int(labels[role])
    rel = f"{camera}/{frame:06d}_mask.png"
    mask_path = ep.root / rel
    preview_path = ep.root / f"{camera}/{frame:06d}_annotation.png"
    write_image(mask_path, label)
    write_image(preview_path, preview(image, masks))
    doc = json.loads((ep.root / "episode.json").read_text(encoding="utf-8"))
    doc["frames"][frame].setdefault("masks", {})[camera] = rel
    doc["mask_labels"] = labels
    write_json(ep.root / "episode.json", doc)  # last: the manifest names a complete mask
    return {"mask": mask_path, "preview": preview_path}


def preview(image: np.ndarray, masks: dict[str, np.ndarray]) -> np.ndarray:
    """The image with each part's mask outlined in its role's colour, (H, W, 3) uint8."""
    import cv2

    out = image.copy()
    for role, m in masks.items():
        contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(out, contours, -1, COLORS[role], 1)
    return out


__all__ = ["annotate", "part_mask", "preview"]
