"""Boxes of masks (pure NumPy), in the pixel-centre convention of :mod:`taskverify.types`."""

from __future__ import annotations

import numpy as np


def mask_box(mask: np.ndarray) -> list[float] | None:
    """Tight ``xyxy`` box of the True pixels of ``mask`` (H, W), or None if there are none.

    Pixel ``(i, j)`` covers ``[i - 0.5, i + 0.5] x [j - 0.5, j + 0.5]``, so the box encloses
    every mask pixel entirely (a single pixel at ``(u, v)`` gives ``[u - .5, v - .5, u + .5,
    v + .5]``). Recordings' ground-truth boxes, cut-outs and synthetic labels all use it.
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
