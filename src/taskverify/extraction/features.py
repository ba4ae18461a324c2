"""Low-level image features and their kernel-density maps (the evidence PAPE scores against).

Three kinds of feature, each as a density over position and (where it has one) orientation:

* **edges**: Canny pixels of the colour image with their *undirected* orientation (the
  gradient angle modulo pi): robust to a background whose contrast with the object flips;
* **gradients**: every pixel's colour gradient with its *directed* angle and its strength
  (clipped): the shading and texture inside an object, which tells its two ends apart;
* **colour**: CIE Lab (OpenCV 8-bit scaling), lightly smoothed.

An image's edge and gradient features are stored as orientation-binned maps blurred by a
Gaussian: the value of bin ``b`` at pixel ``p`` is the kernel density estimate of features
near ``p`` with orientation near bin ``b`` (a Gaussian kernel in position, a Gaussian one
in orientation, from the soft binning). Correlating a model point set with an image then
costs one trilinear look-up per model point (:func:`sample_binned`), independent of the
image's feature count: that is what makes scoring O(model points).

The look-up is written here because OpenCV's ``remap`` interpolates positions only, not a
circular orientation axis, and SciPy's ``map_coordinates`` on a 3-D array cannot wrap one
axis while clamping the others; both would also need the whole channel stack per point.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from taskverify.types import check_image

# Lab channel weights for colour distances: lightness matters less than hue, because the
# lighting of a moving part changes its lightness more than its chromaticity.
LAB_WEIGHTS = np.array([0.5, 1.0, 1.0], np.float32)
COARSE = 2  # the coarse edge maps are kept at 1 / COARSE resolution


@dataclass(frozen=True)
class FeatureParams:
    """How an image's features are computed (taken from :class:`ExtractConfig`).

    Attributes
    ----------
    edge_bins : int
        Undirected orientation bins over ``[0, pi)`` of the edge maps.
    gradient_bins : int
        Directed orientation bins over ``[-pi, pi)`` of the gradient maps.
    canny_low, canny_high : float
        Hysteresis thresholds on the 3x3 Sobel colour-gradient magnitude (Lab units).
    blur_coarse_px, blur_fine_px : float
        Gaussian position kernels of the coarse (search) and fine (refinement) edge maps,
        pixels (standard deviation).
    gradient_ref : float
        Gradient magnitude counted as full strength (weaker gradients count in proportion).
    color_blur_px : float
        Gaussian smoothing of the Lab image before colour look-ups, pixels.
    """

    edge_bins: int = 16
    gradient_bins: int = 16
    canny_low: float = 20.0
    canny_high: float = 50.0
    blur_coarse_px: float = 3.0
    blur_fine_px: float = 1.2
    gradient_ref: float = 120.0
    color_blur_px: float = 1.0


@dataclass(frozen=True)
class ImageFeatures:
    """The features of one image (see the module docstring).

    Attributes
    ----------
    width, height : int
        Image size, pixels.
    lab : array (H, W, 3) float32
        Smoothed Lab image, channels weighted by :data:`LAB_WEIGHTS`.
    edges_coarse : array (H // COARSE, W // COARSE, edge_bins) float32
        Blurred, soft-binned Canny edge densities, coarse kernel, at reduced resolution
        (read them with :func:`sample_edges`).
    edges_fine : array (H, W, edge_bins) float32
        The same with the fine kernel, full resolution, before its scaling by
        :func:`fine_scale` (which :func:`sample_edges` applies to what it reads: the
        scaled map would be float64, twice the memory to fill and read).
    gradients : array (H, W, gradient_bins) float32
        Blurred, soft-binned directed gradient strengths (fine kernel).
    edge_xy : array (N, 2) float32
        Canny pixel coordinates, pixels.
    edge_angle : array (N,) float32
        Their undirected gradient angle in ``[0, pi)``, radians.
    magnitude : array (H, W) float32
        Colour-gradient magnitude, Lab units per pixel (3x3 Sobel scaling).
    direction : array (H, W) float32
        Colour-gradient direction in ``[-pi, pi)``, radians.
    edge_mask : array (H, W) bool
        Canny pixels.
    params : FeatureParams
    """

    width: int
    height: int
    lab: np.ndarray
    edges_coarse: np.ndarray
    edges_fine: np.ndarray
    gradients: np.ndarray
    edge_xy: np.ndarray
    edge_angle: np.ndarray
    magnitude: np.ndarray
    direction: np.ndarray
    edge_mask: np.ndarray
    params: FeatureParams


def color_gradient(lab: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel colour gradient: the Sobel gradient of the Lab channel that changes most.

    Parameters
    ----------
    lab : array (H, W, 3) float32
        Weighted Lab image.

    Returns
    -------
    gx, gy : arrays (H, W) float32
        Gradient along x and y, Lab units per pixel (3x3 Sobel, so 4x a unit step).
    """
    gx = cv2.Sobel(lab, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(lab, cv2.CV_32F, 0, 1, ksize=3)
    m = gx * gx + gy * gy
    # the channel of largest m, the first on ties (= np.argmax over the 3 channels, which
    # is several times slower on so short an axis)
    c1 = m[..., 1] > m[..., 0]
    c2 = m[..., 2] > np.where(c1, m[..., 1], m[..., 0])

    def pick(g):
        return np.where(c2, g[..., 2], np.where(c1, g[..., 1], g[..., 0]))

    return pick(gx), pick(gy)


def _wrap_bins(b: np.ndarray, n: int) -> np.ndarray:
    """``b % n`` for integer bins; a bit mask where ``n`` is a power of two (faster)."""
    return b & (n - 1) if n & (n - 1) == 0 else b % n


def _soft_bin(
    flat_index: np.ndarray,
    angle: np.ndarray,
    weight: np.ndarray,
    n_bins: int,
    period: float,
    shape: tuple[int, int],
    sigma_bins: float = 1.25,
    reach: int = 3,
) -> np.ndarray:
    """Accumulate weighted samples into ``n_bins`` circular orientation maps (H, W, n_bins).

    Each sample (one per pixel at most) is spread over the ``2 * reach + 1`` bins around
    its angle with a Gaussian of ``sigma_bins`` bins (bin ``b`` centred on
    ``(b + 0.5) * period / n``). A kernel this smooth makes the linear interpolation
    between bins at look-up time (:func:`sample_binned`) nearly shift-invariant (within
    about 2% for 1.25 bins), so a match scores the same at every rotation; the narrower
    two-bin (triangular) split would score a match at a bin boundary half as high as one
    at a bin centre.
    """
    u = np.mod(angle, period) * (n_bins / period) - 0.5
    b0 = np.round(u)
    frac = (u - b0).astype(np.float32)
    b0 = b0.astype(np.int64)
    maps = np.zeros(shape[0] * shape[1] * n_bins, np.float32)
    wt = np.asarray(weight, np.float32)
    row = np.asarray(flat_index, np.int64) * n_bins
    for k in range(-reach, reach + 1):
        g = np.exp(-((k - frac) ** 2) / (2.0 * sigma_bins**2))
        maps[row + _wrap_bins(b0 + k, n_bins)] = wt * g
    return maps.reshape(shape[0], shape[1], n_bins)


def _gaussian_kernel(sigma: float) -> np.ndarray:
    """The kernel ``cv2.GaussianBlur`` uses for float images at ``sigma`` (its size rule)."""
    size = int(round(sigma * 8 + 1)) | 1
    return cv2.getGaussianKernel(size, sigma, cv2.CV_32F)


def _blur(stack: np.ndarray, sigma: float) -> np.ndarray:
    """``cv2.GaussianBlur`` with zero borders, as two 1-D passes: the same values (the same
    kernel, separable), about 20 % faster on a 16-channel map, whose cost this is."""
    k = _gaussian_kernel(sigma)
    out = cv2.sepFilter2D(stack, -1, k, k, borderType=cv2.BORDER_CONSTANT)
    return out.reshape(stack.shape)


def _edge_maps(
    flat_index: np.ndarray, angle: np.ndarray, shape: tuple[int, int], p: FeatureParams
) -> tuple[np.ndarray, np.ndarray]:
    """Fine (full resolution) and coarse (1 / COARSE) edge density maps of edge pixels."""
    h, w = shape
    edge_maps = _soft_bin(flat_index, angle, np.ones(flat_index.size), p.edge_bins, np.pi, shape)
    # A straight edge blurred by a unit-sum Gaussian peaks at 1 / (sqrt(2 pi) sigma); the
    # maps are scaled so that it peaks near 1. The coarse map is smooth enough to keep at
    # half resolution (4x less to blur); scores are ratios to the model's own values in
    # the same map, so its scale does not matter.
    fine = _blur(edge_maps, p.blur_fine_px)  # scaled by fine_scale(p) where it is read
    hh, hw = h // COARSE, w // COARSE  # an odd last row or column is left out
    return fine, _coarse_map(edge_maps[: COARSE * hh, : COARSE * hw], p)


def _coarse_map(edge_maps: np.ndarray, p: FeatureParams) -> np.ndarray:
    """The coarse map of soft-binned edges (sides multiples of COARSE): COARSE x COARSE
    blocks averaged (INTER_AREA), blurred and scaled."""
    h, w = edge_maps.shape[0] // COARSE, edge_maps.shape[1] // COARSE
    half = cv2.resize(np.ascontiguousarray(edge_maps), (w, h), interpolation=cv2.INTER_AREA)
    coarse = _blur(half.reshape(h, w, -1), p.blur_coarse_px / COARSE)
    coarse *= np.sqrt(2 * np.pi) * p.blur_coarse_px
    return coarse


def fine_scale(p: FeatureParams) -> np.float64:
    """The factor of the fine edge map (see :func:`_edge_maps`), applied on reading."""
    return np.sqrt(2 * np.pi) * p.blur_fine_px


def _window(lo: int, hi: int, pad: int, size: int) -> tuple[int, int]:
    return max(0, lo - pad), min(size, hi + pad)


def _edge_maps_patched(
    feats: ImageFeatures, xy: np.ndarray, ang: np.ndarray, removed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_edge_maps` of the edges ``xy, ang`` (those of ``feats`` less the pixels
    ``removed``, (K, 2) ints), recomputed only where the removed pixels reach.

    A blurred map's value at a pixel depends only on the edges within its kernel's
    radius, so outside that reach of the removed pixels the maps stay as they are; inside,
    each map is rebuilt from a crop wide enough that every rebuilt value sees the whole
    kernel, as the whole-image computation does (zero borders at the image's edges
    alike). The values are the same as :func:`_edge_maps`' (the tests compare them
    exactly); the cost is that of the removed part's neighbourhood, not of the image.
    """
    p = feats.params
    h, w = feats.height, feats.width
    (x_lo, y_lo), (x_hi, y_hi) = removed.min(0), removed.max(0) + 1
    fine = feats.edges_fine.copy()
    coarse = feats.edges_coarse.copy()

    def rebuilt(x0, y0, x1, y1):  # the soft-binned edge maps of the crop
        inside = (xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0) & (xy[:, 1] < y1)
        cx = xy[inside, 0].astype(np.int64) - x0
        cy = xy[inside, 1].astype(np.int64) - y0
        idx = cy * (x1 - x0) + cx
        shape = (y1 - y0, x1 - x0)
        return _soft_bin(idx, ang[inside], np.ones(idx.size), p.edge_bins, np.pi, shape)

    r = _gaussian_kernel(p.blur_fine_px).size // 2
    ox0, ox1 = _window(x_lo, x_hi, r, w)  # the values that change
    oy0, oy1 = _window(y_lo, y_hi, r, h)
    cx0, cx1 = _window(x_lo, x_hi, 2 * r, w)  # the edges they see
    cy0, cy1 = _window(y_lo, y_hi, 2 * r, h)
    patch = _blur(rebuilt(cx0, cy0, cx1, cy1), p.blur_fine_px)
    fine[oy0:oy1, ox0:ox1] = patch[oy0 - cy0 : oy1 - cy0, ox0 - cx0 : ox1 - cx0]
    # the coarse map, from whole blocks (a removed pixel in an odd last row or column is in
    # no block: the windows below stay in range)
    hw, hh = w // COARSE, h // COARSE
    rc = _gaussian_kernel(p.blur_coarse_px / COARSE).size // 2
    bx_lo, by_lo = x_lo // COARSE, y_lo // COARSE
    bx_hi, by_hi = (x_hi - 1) // COARSE + 1, (y_hi - 1) // COARSE + 1
    ox0, ox1 = _window(bx_lo, bx_hi, rc, hw)
    oy0, oy1 = _window(by_lo, by_hi, rc, hh)
    cx0, cx1 = _window(bx_lo, bx_hi, 2 * rc, hw)
    cy0, cy1 = _window(by_lo, by_hi, 2 * rc, hh)
    patch = _coarse_map(rebuilt(COARSE * cx0, COARSE * cy0, COARSE * cx1, COARSE * cy1), p)
    coarse[oy0:oy1, ox0:ox1] = patch[oy0 - cy0 : oy1 - cy0, ox0 - cx0 : ox1 - cx0]
    return fine, coarse


def without_edges(feats: ImageFeatures, explained: np.ndarray) -> ImageFeatures:
    """The same features with the edge pixels under ``explained`` (H, W) bool removed.

    Used to *explain away* the edges another part accounts for (the target's, where the
    tracker has found it), so that they cannot be mistaken for the object's: a peg's
    bottom, hidden in the hole, must not be matched to the hole's rim.
    """
    ex, ey = feats.edge_xy[:, 0].astype(int), feats.edge_xy[:, 1].astype(int)
    keep = ~explained[ey, ex]
    if keep.all():
        return feats
    xy, ang = feats.edge_xy[keep], feats.edge_angle[keep]
    removed = np.stack([ex[~keep], ey[~keep]], axis=1)
    fine, coarse = _edge_maps_patched(feats, xy, ang, removed)
    return dataclasses.replace(
        feats,
        edges_fine=fine,
        edges_coarse=coarse,
        edge_xy=xy,
        edge_angle=ang,
        edge_mask=feats.edge_mask & ~explained,
    )


def compute_features(image: np.ndarray, params: FeatureParams | None = None) -> ImageFeatures:
    """Compute the edge, gradient and colour features of an RGB image.

    Parameters
    ----------
    image : array (H, W, 3) uint8
        RGB image.
    params : FeatureParams, optional

    Returns
    -------
    ImageFeatures
    """
    p = params or FeatureParams()
    check_image(image)
    h, w = image.shape[:2]
    lab = cv2.cvtColor(image, cv2.COLOR_RGB2LAB).astype(np.float32) * LAB_WEIGHTS
    smooth = cv2.GaussianBlur(lab, (0, 0), 0.8)
    gx, gy = color_gradient(smooth)
    mag = cv2.magnitude(gx, gy)
    direction = np.arctan2(gy, gx).astype(np.float32)
    edges = cv2.Canny(
        np.round(gx).astype(np.int16),
        np.round(gy).astype(np.int16),
        p.canny_low,
        p.canny_high,
        L2gradient=True,
    )
    edge_mask = edges > 0
    idx = np.flatnonzero(edge_mask)
    edge_angle = np.mod(direction.ravel()[idx], np.pi).astype(np.float32)
    fine, coarse = _edge_maps(idx, edge_angle, (h, w), p)
    strength = np.minimum(mag / p.gradient_ref, 1.0).ravel()
    strong = np.flatnonzero(strength > 0.05)
    grads = _soft_bin(
        strong,
        direction.ravel()[strong],
        strength[strong].astype(np.float64),
        p.gradient_bins,
        2 * np.pi,
        (h, w),
        sigma_bins=1.0,
        reach=2,
    )
    grads = _blur(grads, p.blur_fine_px)
    ys, xs = np.divmod(idx, w)
    return ImageFeatures(
        width=w,
        height=h,
        lab=cv2.GaussianBlur(lab, (0, 0), p.color_blur_px) if p.color_blur_px > 0 else lab,
        edges_coarse=coarse,
        edges_fine=fine,
        gradients=grads,
        edge_xy=np.stack([xs, ys], axis=1).astype(np.float32),
        edge_angle=edge_angle,
        magnitude=mag,
        direction=direction,
        edge_mask=edge_mask,
        params=p,
    )


def sample_binned(
    stack: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    angle: np.ndarray,
    period: float,
    scale: float | None = None,
) -> np.ndarray:
    """Trilinear look-up in an orientation-binned map, circular in orientation.

    Parameters
    ----------
    stack : array (H, W, B) float32
        Binned density maps; bin ``b`` is centred on ``(b + 0.5) * period / B``.
    x, y : arrays, same shape S
        Positions, pixels. Points outside the image read 0.
    angle : array, shape S
        Orientations, radians (any value; wrapped by ``period``).
    period : float
        ``pi`` for undirected maps, ``2 pi`` for directed ones.
    scale : float, optional
        A factor on every value read, before the interpolation (as if the map had been
        multiplied by it).

    Returns
    -------
    values : array, shape S, float32
    """
    h, w, nb = stack.shape
    flat = stack.reshape(-1)
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    xc = np.clip(x, 0, w - 1.001)
    yc = np.clip(y, 0, h - 1.001)
    x0 = xc.astype(np.int64)
    y0 = yc.astype(np.int64)
    fx = (xc - x0).astype(np.float32)
    fy = (yc - y0).astype(np.float32)
    u = np.mod(angle, period) * (nb / period) - 0.5
    b0 = np.floor(u)
    fb = (u - b0).astype(np.float32)
    b0 = b0.astype(np.int64)
    base = (y0 * w + x0) * nb
    i0 = base + _wrap_bins(b0, nb)
    i1 = base + _wrap_bins(b0 + 1, nb)
    gb, gx, gy = 1 - fb, 1 - fx, 1 - fy
    row = w * nb
    out = None
    # the four corners read through shifted views of the map (no index arithmetic per
    # corner); the sum's order and each term's are the plain formula's
    for off, wt in ((0, gx * gy), (nb, fx * gy), (row, gx * fy), (row + nb, fx * fy)):
        at = flat[off:]
        a0, a1 = np.take(at, i0), np.take(at, i1)
        if scale is not None:
            a0, a1 = a0 * scale, a1 * scale
        term = wt * (gb * a0 + fb * a1)
        if out is None:
            out = np.asarray(term, np.float32)  # (a float64 map's terms are summed in float32)
        else:
            out += term
    out[~inside] = 0.0
    return out


def sample_edges(
    feats: ImageFeatures, x: np.ndarray, y: np.ndarray, angle: np.ndarray, fine: bool = True
) -> np.ndarray:
    """Edge density at full-resolution positions ``x, y`` (pixels) and undirected ``angle``.

    Reads the fine map, or the reduced-resolution coarse map (pixel ``i`` of which covers
    full-resolution pixels ``COARSE * i ... COARSE * i + COARSE - 1``).
    """
    if fine:
        return sample_binned(feats.edges_fine, x, y, angle, np.pi, fine_scale(feats.params))
    k = 1.0 / COARSE
    off = 0.5 * (1.0 - k)
    return sample_binned(feats.edges_coarse, x * k - off, y * k - off, angle, np.pi)


def sample_bilinear(
    image: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear look-up of a multi-channel image at float positions.

    Parameters
    ----------
    image : array (H, W, C) float32
    x, y : arrays, same shape S, pixels

    Returns
    -------
    values : array, shape S + (C,), float32
    inside : array, shape S, bool
        Which positions lie in the image (values outside are clamped to the border).
    """
    h, w, c = image.shape
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    xs = np.clip(x, 0, w - 1.001)
    ys = np.clip(y, 0, h - 1.001)
    x0 = xs.astype(np.int64)
    y0 = ys.astype(np.int64)
    fx = (xs - x0).astype(np.float32)[..., None]
    fy = (ys - y0).astype(np.float32)[..., None]
    gx, gy = 1 - fx, 1 - fy
    flat = image.reshape(-1, c)
    i = y0 * w + x0

    def at(off):  # rows i + off; np.take is several times faster than indexing here
        return np.take(flat[off:], i, axis=0)

    v = gx * gy * at(0) + fx * gy * at(1) + gx * fy * at(w) + fx * fy * at(w + 1)
    return v, inside
