"""Square windows around a target box, and their crops: what the success verifier sees.

A *window* is ``(cx, cy, side)`` in image pixels (the pixel-centre convention of
:mod:`taskverify.types`). The training crops (:mod:`taskverify.synth.verdicts`) and the
crops at inference (:mod:`taskverify.status.estimator`) are both cut here, so that the
verifier (:mod:`taskverify.models.verifier`) sees the same thing in both.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

CROP = 96  # crop side in pixels fed to the network
CONTEXT = 1.8  # window side / the target box's longer side: the target and what stands on it
MIN_WINDOW_PX = 16.0  # a window smaller than this says nothing; it is not cropped


def target_window(box: Sequence[float], context: float = CONTEXT) -> tuple[float, float, float]:
    """The square window ``(cx, cy, side)`` around a box ``(x0, y0, x1, y1)``, pixels."""
    x0, y0, x1, y1 = (float(v) for v in box)
    side = context * max(x1 - x0, y1 - y0, 1.0)
    return (x0 + x1) / 2.0, (y0 + y1) / 2.0, side


def crop(image: np.ndarray, window: Sequence[float], size: int = CROP) -> np.ndarray:
    """Resample ``window`` of ``image`` (H, W, 3) uint8 to (size, size, 3) uint8.

    The window is rounded to whole pixels (half a pixel of shift, well under what the
    training's window jitter varies); pixels outside the image repeat its border, so a
    target near the edge keeps its look. Area interpolation when shrinking (no aliasing).
    """
    import cv2

    cx, cy, side = (float(v) for v in window)
    half = max(side, 2.0) / 2.0
    x0, y0 = int(round(cx - half)), int(round(cy - half))
    n = max(2, int(round(2 * half)))
    h, w = image.shape[:2]
    pad = max(0, -x0, -y0, x0 + n - w, y0 + n - h)
    src = image
    if pad:
        src = cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    patch = src[y0 + pad : y0 + pad + n, x0 + pad : x0 + pad + n]
    interp = cv2.INTER_AREA if n > size else cv2.INTER_LINEAR
    return cv2.resize(patch, (size, size), interpolation=interp)
