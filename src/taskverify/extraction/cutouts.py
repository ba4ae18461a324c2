"""RGBA cut-outs of parts (the synthesis stage pastes them onto new backgrounds)."""

from __future__ import annotations

import os

import cv2
import numpy as np

from taskverify.dataset.io import write_bytes


def mask_box(mask: np.ndarray) -> list[float] | None:
    """``xyxy`` box enclosing a mask's pixels (pixel-edge bounds), or None if empty.

    Pixel ``(i, j)`` covers ``[i - 0.5, i + 0.5] x [j - 0.5, j + 0.5]``, the convention
    of the recordings' ground-truth boxes.
    """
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


def write_rgba(path: str | os.PathLike, rgb: np.ndarray, alpha: np.ndarray) -> None:
    """Write an RGBA PNG atomically: ``rgb`` (h, w, 3) uint8, ``alpha`` (h, w) bool -> 0/255."""
    bgra = np.dstack([rgb[..., ::-1], np.where(alpha, 255, 0).astype(np.uint8)])
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(bgra))
    if not ok:
        raise ValueError(f"{path}: OpenCV could not encode the cut-out")
    write_bytes(path, buf.tobytes())


def cut_out(
    image: np.ndarray, mask: np.ndarray, center
) -> tuple[np.ndarray, np.ndarray, list[float], list[float]]:
    """Crop an image and mask to the mask's box.

    Parameters
    ----------
    image : array (H, W, 3) uint8
    mask : array (H, W) bool, not empty
    center : (x, y)
        The part's centre in the image, pixels.

    Returns
    -------
    rgb : array (h, w, 3) uint8
    alpha : array (h, w) bool
    box : [x0, y0, x1, y1]
        The crop in the source image (pixel-edge bounds; crop pixel (0, 0) is source pixel
        ``(x0 + 0.5, y0 + 0.5)``).
    center : [x, y]
        The part's centre in crop pixels.
    """
    box = mask_box(mask)
    if box is None:
        raise ValueError("cut_out of an empty mask")
    c0, r0 = int(box[0] + 0.5), int(box[1] + 0.5)
    c1, r1 = int(box[2] + 0.5), int(box[3] + 0.5)
    rgb = image[r0:r1, c0:c1].copy()
    alpha = mask[r0:r1, c0:c1].copy()
    return rgb, alpha, box, [float(center[0]) - c0, float(center[1]) - r0]
