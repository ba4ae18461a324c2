"""RGBA cut-outs of parts (the synthesis stage pastes them onto new backgrounds)."""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from taskverify.dataset.io import write_bytes

if TYPE_CHECKING:
    from taskverify.dataset import Episode
    from taskverify.extraction.model import AppearanceModel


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


def relative_posix(path: str | os.PathLike, root: str | os.PathLike) -> str:
    """``path`` relative to ``root``, with ``/`` separators (how the extraction's files
    name an episode of the workspace)."""
    return Path(os.path.relpath(path, root)).as_posix()


def warped_mask_inside(model: AppearanceModel, pose: np.ndarray, size) -> np.ndarray | None:
    """The model mask at ``pose`` in an image of ``size`` (width, height), or None if a
    part of it would fall outside the image (a cut-out of it would be clipped)."""
    m = model.warped_mask(pose, size)
    expected = model.mask.sum() * float(pose[3]) ** 2
    if m.sum() < 0.95 * expected:
        return None
    return m


class CutoutCollector:
    """Writes cut-outs under ``folder`` and keeps their ``cutouts.json`` entries, numbered
    per instance, camera and role (``n = 0`` first: the model view).

    Parameters
    ----------
    folder : Path
        The task's extraction folder (``DIR/extraction/<task>``).
    root : Path
        The workspace root, that the entries' episode paths are relative to.
    """

    def __init__(self, folder: Path, root: Path):
        self.folder = folder
        self.root = root
        self.entries: list[dict[str, Any]] = []
        self.count: dict[tuple[str, str, str], int] = defaultdict(int)

    def add(
        self,
        instance: str,
        camera: str,
        role: str,
        image: np.ndarray,
        mask: np.ndarray,
        center,
        theta: float,
        episode: Episode,
        frame: int,
    ) -> None:
        """Cut ``mask`` out of ``image`` (frame ``frame`` of ``episode``), the part's centre
        at ``center`` (x, y pixels) and its axis at ``theta`` (radians); write it."""
        key = (instance, camera, role)
        n = self.count[key]
        rel = f"cutouts/{instance}/{camera}_{role}_{n}.png"
        rgb, alpha, box, c = cut_out(image, mask, center)
        write_rgba(self.folder / rel, rgb, alpha)
        self.count[key] = n + 1
        self.entries.append(
            {
                "instance": instance,
                "camera": camera,
                "role": role,
                "file": rel,
                "center": c,
                "theta": float(theta),
                "source": {"episode": relative_posix(episode.root, self.root), "frame": frame},
                "box": box,
            }
        )
