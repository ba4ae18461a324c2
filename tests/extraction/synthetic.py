"""Synthetic test images: a flat part drawn at a known similarity transform on clutter.

The part is a polygon (in part-frame pixels at scale 1, centred near the origin) with a
second-colour patch, drawn anti-aliased; the background is a smooth random texture with a
few random rectangles. Because the transform is known exactly, so is where the model's
centre and axis land in every image.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

# an asymmetric part (a tapered bar with a notch): no in-plane symmetry
ASYMMETRIC = np.array(
    [[-40, -12], [30, -12], [44, -4], [44, 6], [30, 12], [0, 12], [-6, 4], [-14, 12], [-40, 12]],
    float,
)
# a rectangle: 2-fold symmetric outline (and symmetric colours)
RECTANGLE = np.array([[-36, -14], [36, -14], [36, 14], [-36, 14]], float)


def background(rng: np.random.Generator, size=(400, 320), clutter: int = 6) -> np.ndarray:
    """A smooth random texture with ``clutter`` random rectangles, (H, W, 3) uint8 RGB."""
    w, h = size
    low = rng.uniform(60, 200, (h // 40 + 2, w // 40 + 2, 3)).astype(np.float32)
    img = cv2.resize(low, (w, h), interpolation=cv2.INTER_CUBIC)
    img += rng.normal(0, 4, img.shape).astype(np.float32)
    img = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(clutter):
        x0, y0 = rng.integers(0, w - 30), rng.integers(0, h - 30)
        ww, hh = rng.integers(10, 45, 2)
        color = tuple(int(c) for c in rng.integers(20, 235, 3))
        cv2.rectangle(img, (int(x0), int(y0)), (int(x0 + ww), int(y0 + hh)), color, -1)
    return img


def transform(points: np.ndarray, pose) -> np.ndarray:
    """Part-frame points (N, 2) moved by ``pose`` = (x, y, angle, scale) -> pixels (N, 2)."""
    x, y, a, s = pose
    c, sn = math.cos(a) * s, math.sin(a) * s
    p = np.asarray(points, float)
    return np.stack([x + c * p[:, 0] - sn * p[:, 1], y + sn * p[:, 0] + c * p[:, 1]], axis=1)


def draw_part(
    image: np.ndarray,
    polygon: np.ndarray,
    pose,
    color=(200, 40, 30),
    color2=(250, 210, 40),
    patch: bool = True,
) -> np.ndarray:
    """Draw the part in place; returns its mask (H, W) bool (pixels at least half covered)."""
    h, w = image.shape[:2]
    shift = 4
    pts = np.round(transform(polygon, pose) * (1 << shift)).astype(np.int32)
    cover = np.zeros((h, w), np.uint8)
    cv2.fillPoly(cover, [pts], 255, lineType=cv2.LINE_AA, shift=shift)
    layer = np.zeros_like(image)
    cv2.fillPoly(layer, [pts], color, lineType=cv2.LINE_AA, shift=shift)
    if patch:
        x0, x1 = polygon[:, 0].min(), polygon[:, 0].max()
        y0, y1 = polygon[:, 1].min(), polygon[:, 1].max()
        px = x0 + 0.1 * (x1 - x0)
        sq = np.array(
            [
                [px, y0 + 0.25 * (y1 - y0)],
                [px + 0.25 * (x1 - x0), y0 + 0.25 * (y1 - y0)],
                [px + 0.25 * (x1 - x0), y1 - 0.25 * (y1 - y0)],
                [px, y1 - 0.25 * (y1 - y0)],
            ]
        )
        spts = np.round(transform(sq, pose) * (1 << shift)).astype(np.int32)
        cv2.fillPoly(layer, [spts], color2, lineType=cv2.LINE_AA, shift=shift)
    a = cover.astype(np.float32)[..., None] / 255.0
    image[:] = np.clip(image * (1 - a) + layer * a + 0.5, 0, 255).astype(np.uint8)
    return cover >= 128


def occlude(
    image: np.ndarray, polygon: np.ndarray, pose, fraction: float, color=(90, 90, 95)
) -> None:
    """Cover about ``fraction`` of the part's length (its +x end) with a grey slab."""
    x0, x1 = polygon[:, 0].min(), polygon[:, 0].max()
    y0, y1 = polygon[:, 1].min(), polygon[:, 1].max()
    cut = x1 - fraction * (x1 - x0)
    slab = np.array([[cut, y0 - 12], [x1 + 12, y0 - 12], [x1 + 12, y1 + 12], [cut, y1 + 12]])
    pts = np.round(transform(slab, pose)).astype(np.int32)
    cv2.fillPoly(image, [pts], color)


def scene(rng, polygon, pose, occlusion: float = 0.0, size=(400, 320), patch=True):
    """An image with the part at ``pose``; returns (image, mask of the visible part)."""
    img = background(rng, size)
    mask = draw_part(img, polygon, pose, patch=patch)
    if occlusion > 0:
        before = img.copy()
        occlude(img, polygon, pose, occlusion)
        mask &= np.all(img == before, axis=2)
    return img, mask
