"""Pasting cut-outs into images: the geometric transform, edge blends and their labels.

Pure NumPy + OpenCV. A cut-out is an RGBA crop (alpha = the part's mask) with the part's
centre ``(cx, cy)`` in crop pixels and the image angle ``theta`` of its principal axis. A
paste places it at ``(x, y)`` rotated by ``rotation`` (radians, our convention: from +x
toward +y, i.e. clockwise on screen) and scaled by ``scale``, so the pasted part's centre is
exactly ``(x, y)`` and its angle ``theta + rotation``.

Blends (Dwibedi et al., ICCV 2017: several blends of the same scene beat any one):
``none`` (hard alpha), ``gaussian`` (Gaussian-blurred alpha), ``box`` (box-blurred alpha),
``motion`` (the pasted part and its alpha smeared along a random direction).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from taskverify.geometry.boxes import mask_box

__all__ = ["BLENDS", "Cutout", "PasteResult", "blend_alpha", "mask_box", "paste", "paste_matrix"]

BLENDS = ("none", "gaussian", "box", "motion")


@dataclass(frozen=True)
class Cutout:
    """An RGBA cut-out of one part, (h, w, 4) uint8, with its centre and angle in the crop."""

    rgba: np.ndarray
    center: tuple[float, float]
    theta: float
    task: str = ""
    instance: str = ""
    role: str = ""
    camera: str = ""
    scale: float = 1.0  # image scale of the pose it was cut at (1 = the model view)
    source: tuple[str, int] = ("", -1)  # (episode, frame) it was cut from, if known

    def __post_init__(self) -> None:
        a = self.rgba
        if a.ndim != 3 or a.shape[2] != 4 or a.dtype != np.uint8:
            raise ValueError(f"cut-out must be (h, w, 4) uint8 RGBA, got {a.dtype} {a.shape}")
        if not (a[..., 3] > 0).any():
            raise ValueError("cut-out has an empty mask")


def paste_matrix(cut: Cutout, x: float, y: float, rotation: float, scale: float) -> np.ndarray:
    """2 x 3 affine map from crop pixels to image pixels (pixel-centre convention).

    Rotation by ``rotation`` (clockwise on screen for positive values, as theta grows from
    +x toward +y) and scaling by ``scale`` about the cut-out's centre, which lands on
    ``(x, y)``.

    Parameters
    ----------
    cut : Cutout
    x, y : float
        Where the cut-out's centre lands, image pixels.
    rotation : float
        Radians.
    scale : float
        Image pixels per crop pixel.

    Returns
    -------
    array (2, 3)
        For ``cv2.warpAffine``: crop pixel ``(u, v, 1)`` -> image pixel.
    """
    c, s = np.cos(rotation) * scale, np.sin(rotation) * scale
    cx, cy = cut.center
    # [u', v'] = [[c, -s], [s, c]] @ ([u, v] - centre) + (x, y): with y down this turns +x
    # toward +y by `rotation`.
    return np.array([[c, -s, x - c * cx + s * cy], [s, c, y - s * cx - c * cy]])


def blend_alpha(alpha: np.ndarray, blend: str, rng: np.random.Generator) -> np.ndarray:
    """Soften a float alpha map (values in [0, 1]) for a blend kind."""
    if blend == "none":
        return alpha
    if blend == "gaussian":
        return cv2.GaussianBlur(alpha, (0, 0), sigmaX=float(rng.uniform(0.6, 1.5)))
    if blend == "box":
        k = int(rng.choice([3, 5]))
        return cv2.blur(alpha, (k, k))
    if blend == "motion":
        return alpha  # motion blur is applied to colour and alpha together in `paste`
    raise ValueError(f"unknown blend {blend!r}; blends are {BLENDS}")


def _motion_kernel(rng: np.random.Generator) -> np.ndarray:
    k = int(rng.choice([5, 7, 9]))
    kernel = np.zeros((k, k), np.float32)
    angle = rng.uniform(0, np.pi)
    c = (k - 1) / 2
    for t in np.linspace(-c, c, 2 * k):
        kernel[int(round(c + t * np.sin(angle))), int(round(c + t * np.cos(angle)))] = 1.0
    return kernel / kernel.sum()


@dataclass
class PasteResult:
    """Where a paste landed: the pixels it covers (before later occlusion) and its pose.

    The covered pixels are kept as ``local``, a bool mask of the image ``region`` (a pair of
    slices, rows then columns) the paste touched; :attr:`mask` is the full-image mask. A
    paste that missed the image has an empty region.
    """

    region: tuple[slice, slice]
    local: np.ndarray  # bool, the region's shape: pixels the part covers (alpha > 0.5)
    shape: tuple[int, int]  # (H, W) of the image
    center: tuple[float, float]
    theta: float
    area: int  # pixels of the part as pasted, including any outside the image

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: the pixels the part covers."""
        full = np.zeros(self.shape, bool)
        full[self.region] = self.local
        return full


def paste(
    image: np.ndarray,
    cut: Cutout,
    x: float,
    y: float,
    rotation: float,
    scale: float,
    blend: str,
    rng: np.random.Generator,
    brightness: float = 1.0,
) -> PasteResult:
    """Paste ``cut`` into ``image`` in place (uint8 RGB) and return where it landed.

    Only the part's bounding region is warped, so a paste costs O(part area), not
    O(image area).

    Parameters
    ----------
    image : array (H, W, 3) uint8
        Changed in place.
    cut : Cutout
    x, y, rotation, scale : float
        The paste's pose, as :func:`paste_matrix`'s.
    blend : one of :data:`BLENDS`
        How the part's edge is blended into the image.
    rng : numpy Generator
        For the blend's randomness (its blur's size, a motion blur's direction).
    brightness : float
        Factor on the part's colours (per-paste lighting variation).

    Returns
    -------
    PasteResult
        The pixels the part covers, its centre ``(x, y)`` and image angle
        ``cut.theta + rotation``, and its area as pasted (also outside the image).
    """
    H, W = image.shape[:2]
    M = paste_matrix(cut, x, y, rotation, scale)
    h, w = cut.rgba.shape[:2]
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    pts = corners @ M[:, :2].T + M[:, 2]
    x0 = int(np.floor(pts[:, 0].min())) - 2
    y0 = int(np.floor(pts[:, 1].min())) - 2
    x1 = int(np.ceil(pts[:, 0].max())) + 3
    y1 = int(np.ceil(pts[:, 1].max())) + 3
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
    theta = cut.theta + rotation
    if cx1 <= cx0 or cy1 <= cy0:
        area = _warped_area(cut, M, x0, y0, x1, y1)
        nowhere = (slice(0, 0), slice(0, 0))
        return PasteResult(nowhere, np.zeros((0, 0), bool), (H, W), (x, y), theta, area)
    Ml = M.copy()
    Ml[:, 2] -= (cx0, cy0)
    size = (cx1 - cx0, cy1 - cy0)
    patch = cv2.warpAffine(
        cut.rgba,
        Ml,
        size,
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(0, 0, 0, 0),
    )
    color = patch[..., :3].astype(np.float32)
    alpha = patch[..., 3].astype(np.float32) / 255.0
    hard = alpha > 0.5
    if blend == "motion":
        kernel = _motion_kernel(rng)
        premult = cv2.filter2D(color * alpha[..., None], -1, kernel)
        alpha = cv2.filter2D(alpha, -1, kernel)
        color = premult / np.maximum(alpha[..., None], 1e-6)
    else:
        alpha = blend_alpha(alpha, blend, rng)
    if brightness != 1.0:
        color = color * brightness
    region = image[cy0:cy1, cx0:cx1].astype(np.float32)
    out = region + alpha[..., None] * (np.clip(color, 0, 255) - region)
    image[cy0:cy1, cx0:cx1] = np.clip(out + 0.5, 0, 255).astype(np.uint8)
    region = (slice(cy0, cy1), slice(cx0, cx1))
    # a paste inside the image covers what its warped alpha covers: no second warp
    inside = (cx0, cy0, cx1, cy1) == (x0, y0, x1, y1)
    area = int(hard.sum()) if inside else _warped_area(cut, M, x0, y0, x1, y1)
    return PasteResult(region, hard, (H, W), (x, y), theta, area)


def _warped_area(cut: Cutout, M: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> int:
    """Pixels the pasted part covers in an unbounded image (for the truncation fraction)."""
    Ml = M.copy()
    Ml[:, 2] -= (x0, y0)
    a = cv2.warpAffine(cut.rgba[..., 3], Ml, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR)
    return int((a > 127).sum())
