"""Background images for compositing: empty-scene captures, procedural cloths, user images.

Never the held-out evaluation episodes. Procedural cloths are generated with NumPy/OpenCV
(smooth noise, stripes, checks, weave, gradients under random colours and lighting), so the
pool is unbounded; user folders and empty-scene captures from the recorder add realism.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from taskverify.dataset.io import read_image
from taskverify.errors import InputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp")


def _smooth_noise(rng: np.random.Generator, h: int, w: int, cell: int) -> np.ndarray:
    small = rng.random((max(2, h // cell), max(2, w // cell))).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


def procedural_background(
    rng: np.random.Generator, width: int = 400, height: int = 320
) -> np.ndarray:
    """A random cloth-like texture under a random light gradient, (H, W, 3) uint8."""
    kind = rng.integers(0, 5)
    c0 = rng.uniform(0, 255, 3).astype(np.float32)
    if rng.random() < 0.6:  # most table cloths are muted: pull toward their grey
        c0 = c0.mean() + rng.uniform(0.2, 0.6) * (c0 - c0.mean())
    c1 = np.clip(c0 + rng.normal(0, 60, 3), 0, 255).astype(np.float32)
    # 1-D coordinates broadcast against each other: no full-size grids to allocate
    yy = np.arange(height, dtype=np.float32)[:, None]
    xx = np.arange(width, dtype=np.float32)[None, :]
    if kind == 0:  # smooth blotches
        t = _smooth_noise(rng, height, width, int(rng.integers(8, 60)))
    elif kind == 1:  # stripes
        period = rng.uniform(6, 40)
        ang = rng.uniform(0, np.pi)
        w = np.float32(2 * np.pi / period)
        wx, wy = np.float32(np.cos(ang)) * w, np.float32(np.sin(ang)) * w
        t = 0.5 + 0.5 * np.sin(xx * wx + yy * wy)
    elif kind == 2:  # checks
        period = int(rng.integers(8, 48))
        t = (((xx // period) + (yy // period)) % 2).astype(np.float32)
    elif kind == 3:  # weave: two crossed fine stripes
        p = rng.uniform(3, 8)
        w = np.float32(2 * np.pi / p)
        t = 0.25 * (2 + np.sin(xx * w) + np.sin(yy * w))
    else:  # plain
        t = np.zeros((height, width), np.float32)
    fine = _smooth_noise(rng, height, width, 2)
    gx, gy = rng.normal(0, 0.4, 2)
    light = (
        1.0
        + np.float32(gx) * (xx / np.float32(width) - 0.5)
        + np.float32(gy) * (yy / np.float32(height) - 0.5)
    )
    # one grey-level field for the fine noise and the light, then the colours
    gain = (0.9 + 0.2 * fine) * np.clip(light, 0.4, 1.6)
    t = np.broadcast_to(t, (height, width))
    img = np.empty((height, width, 3), np.float32)
    for c in range(3):
        img[..., c] = (c0[c] + t * (c1[c] - c0[c])) * gain
    return np.clip(img, 0, 255).astype(np.uint8)


def fit_to_size(
    img: np.ndarray, width: int, height: int, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Random (or centred) crop to the aspect ratio, then resize to ``width x height``."""
    h, w = img.shape[:2]
    target = width / height
    if w / h > target:
        cw, ch = int(round(h * target)), h
    else:
        cw, ch = w, int(round(w / target))
    x0 = 0 if rng is None else int(rng.integers(0, w - cw + 1))
    y0 = 0 if rng is None else int(rng.integers(0, h - ch + 1))
    if rng is None:
        x0, y0 = (w - cw) // 2, (h - ch) // 2
    crop = img[y0 : y0 + ch, x0 : x0 + cw]
    if crop.shape[:2] == (height, width):
        return np.ascontiguousarray(crop)
    return cv2.resize(crop, (width, height), interpolation=cv2.INTER_AREA)


def load_background_folder(
    folder: str | os.PathLike, width: int = 400, height: int = 320, limit: int = 2000
) -> list[np.ndarray]:
    """Every image in ``folder`` fitted to the size; an empty or unreadable folder raises."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "backgrounds folder not found")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(folder, f"backgrounds folder has no images ({', '.join(IMAGE_SUFFIXES)})")
    return [fit_to_size(read_image(p), width, height) for p in files[:limit]]
