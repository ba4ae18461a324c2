"""Appearance model of a part learned from one view: an image and a mask of the part.

The model is a set of feature points in the part's own frame (pixel offsets from its
labelled centre in the model view, by default the mask's centroid), each with what the image
should show there:

* edge points: Canny pixels in and at the border of the mask, with their undirected
  orientation (the silhouette and the strong internal edges);
* gradient points: strong colour gradients *inside* the mask with their directed angle
  (shading and texture, which break the 180-degree ambiguity of undirected edges);
* colour points: Lab colours sampled inside the eroded mask.

Each point's kernel-density value in the model view itself is kept (``*_self``), so a
point's score in another image is its density there relative to its own, clipped at 1: a
truncated kernel, so that an occluded point costs its share of the score and no more, and
clutter cannot raise a point above a perfect match. The model's self-match score is 1 by
that construction and is kept as :attr:`AppearanceModel.self_score` (the normaliser of
detection scores).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from taskverify.errors import InputError
from taskverify.extraction.features import (
    FeatureParams,
    ImageFeatures,
    compute_features,
    sample_binned,
    sample_edges,
)
from taskverify.geometry.angles import wrap_to_symmetry
from taskverify.types import check_box, check_finite, check_image


@dataclass(frozen=True)
class ModelParams:
    """Budgets and weights of an appearance model (taken from :class:`ExtractConfig`).

    Attributes
    ----------
    edge_points, gradient_points, color_points : int
        Feature budgets (points kept after subsampling).
    hough_points : int
        Edge points that vote in the Hough proposals (spread by farthest-point sampling).
    min_edge_points : int
        Fewer edge points than this and the part cannot be localised: InputError.
    weights : (float, float, float)
        Weights of the edge, gradient and colour terms of the score (renormalised over the
        terms the model has points for).
    color_sigma : float
        Kernel width of the colour term, weighted Lab units.
    gradient_min : float
        Gradient strength (fraction of ``FeatureParams.gradient_ref``) a gradient point needs.
    """

    edge_points: int = 120
    gradient_points: int = 60
    color_points: int = 60
    hough_points: int = 48
    min_edge_points: int = 12
    weights: tuple[float, float, float] = (0.55, 0.15, 0.30)
    color_sigma: float = 14.0
    gradient_min: float = 0.3


@dataclass(frozen=True)
class AppearanceModel:
    """A part's appearance in its model view (see the module docstring).

    Coordinates are pixels of the model view; offsets are relative to :attr:`center`.

    Attributes
    ----------
    center : array (2,)
        The part's labelled centre in the model view, pixels: the centroid of its mask
        unless :func:`learn_model` was given another.
    theta0 : float
        Image angle of the part's principal axis in the model view, radians, wrapped to
        the symmetry order: the mask's major axis (:func:`principal_axis`) refined by the
        edges along it (:func:`edge_axis`).
    symmetry_order : int
        Order of the part's in-plane symmetry (used to wrap reported angles).
    edge_xy : array (Ne, 2) float32
        Edge-point offsets; ``edge_angle`` (Ne,) their undirected angle in ``[0, pi)``;
        ``edge_self_coarse``, ``edge_self_fine`` (Ne,) their own densities.
    grad_xy : array (Ng, 2) float32
        Gradient-point offsets; ``grad_angle`` (Ng,) directed angles; ``grad_self`` (Ng,).
    color_xy : array (Nc, 2) float32
        Colour-point offsets; ``color_lab`` (Nc, 3) their weighted Lab colour.
    hough_index : array (Nh,) int
        Indices of the edge points that vote for proposals.
    edge_all_xy : array (Na, 2) float32
        Offsets of *all* the model view's edge pixels on the part (before subsampling):
        where the part's edges are, to explain them away (:meth:`edge_mask`).
    weights : array (3,)
        Normalised weights of the edge, gradient and colour terms.
    color_sigma : float
    radius : float
        Largest offset of any model point, pixels.
    mask : array (h, w) bool
        The model mask cropped to its box; ``mask_origin`` (2,) the box's top-left pixel
        in the model view.
    crop : array (h, w, 3) uint8
        The model view's RGB pixels in the same box.
    feature_params : FeatureParams
        The feature settings the model was learned with (images must use the same).
    self_score : float
        Score of the model on its own view at the identity pose (the normaliser).
    """

    center: np.ndarray
    theta0: float
    symmetry_order: int
    edge_xy: np.ndarray
    edge_angle: np.ndarray
    edge_self_coarse: np.ndarray
    edge_self_fine: np.ndarray
    grad_xy: np.ndarray
    grad_angle: np.ndarray
    grad_self: np.ndarray
    color_xy: np.ndarray
    color_lab: np.ndarray
    hough_index: np.ndarray
    edge_all_xy: np.ndarray
    weights: np.ndarray
    color_sigma: float
    radius: float
    mask: np.ndarray
    mask_origin: np.ndarray
    crop: np.ndarray
    feature_params: FeatureParams
    self_score: float = 1.0

    @property
    def edge_ax(self) -> np.ndarray:
        """Edge offsets in the axis frame (rotated by ``-theta0``), (Ne, 2)."""
        return _to_axis(self.edge_xy, self.theta0)

    @property
    def grad_ax(self) -> np.ndarray:
        return _to_axis(self.grad_xy, self.theta0)

    @property
    def color_ax(self) -> np.ndarray:
        return _to_axis(self.color_xy, self.theta0)

    @property
    def edge_beta(self) -> np.ndarray:
        """Edge normal angles in the axis frame, (Ne,) radians."""
        return self.edge_angle.astype(np.float64) - self.theta0

    @property
    def grad_beta(self) -> np.ndarray:
        return self.grad_angle.astype(np.float64) - self.theta0

    @property
    def n_points(self) -> int:
        return len(self.edge_xy) + len(self.grad_xy) + len(self.color_xy)

    def linear_map(self, pose) -> np.ndarray:
        """The 2x2 map (model-view offsets -> image offsets) of ``pose`` (6,).

        ``scale * R(theta0 + alpha) @ [[exp(u), v], [0, exp(-u)]] @ R(-theta0)``: the
        deformation acts in the part's axis frame (see :mod:`taskverify.extraction.pose`).
        """
        _, _, a, sc, u, v = (float(t) for t in pose)
        return (
            sc
            * _rot(self.theta0 + a)
            @ np.array([[math.exp(u), v], [0.0, math.exp(-u)]])
            @ _rot(-self.theta0)
        )

    def affine(self, pose) -> np.ndarray:
        """The 2x3 map from model-view pixels to image pixels of ``pose`` (6,)."""
        A = self.linear_map(pose)
        t = np.array([float(pose[0]), float(pose[1])]) - A @ self.center
        return np.hstack([A, t[:, None]])

    def warped_mask(self, pose, size: tuple[int, int]) -> np.ndarray:
        """The model mask moved to ``pose`` (6,) in an image of ``size`` = (width, height).

        Returns
        -------
        mask : array (H, W) bool
        """
        m = self.affine(pose)
        m[:, 2] += m[:, :2] @ self.mask_origin  # the mask is stored cropped
        warped = cv2.warpAffine(
            self.mask.astype(np.uint8) * 255, m, tuple(size), flags=cv2.INTER_LINEAR
        )
        return warped >= 128


def _to_axis(xy: np.ndarray, theta0: float) -> np.ndarray:
    c, s = math.cos(theta0), math.sin(theta0)
    x, y = xy[:, 0].astype(np.float64), xy[:, 1].astype(np.float64)
    return np.stack([c * x + s * y, -s * x + c * y], axis=1)


def _rot(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def edge_mask(model: AppearanceModel, pose, size: tuple[int, int], radius: int = 2) -> np.ndarray:
    """Pixels within ``radius`` of the part's edges when it is at ``pose``, (H, W) bool.

    Parameters
    ----------
    model : AppearanceModel
    pose : array (6,)
    size : (width, height)
    radius : int
        Dilation, pixels.
    """
    A = model.linear_map(pose)
    q = model.edge_all_xy.astype(np.float64) @ A.T + np.array([pose[0], pose[1]], float)
    u = np.round(q[:, 0]).astype(int)
    v = np.round(q[:, 1]).astype(int)
    w, h = size
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    out = np.zeros((h, w), np.uint8)
    out[v[ok], u[ok]] = 1
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    return cv2.dilate(out, k) > 0


def principal_axis(mask: np.ndarray, order: int = 1) -> tuple[np.ndarray, float]:
    """Centroid and principal-axis angle of a binary mask.

    The axis is the major axis of the second moments; for order-1 parts (no symmetry) its
    direction is the one along which the mask's third moment (skewness) is positive, i.e.
    toward the side whose extent is thinner and longer, a convention that needs no label.

    Parameters
    ----------
    mask : array (H, W) bool
    order : int
        Symmetry order; the angle is wrapped to ``[-pi/order, pi/order)``.

    Returns
    -------
    centroid : array (2,), pixels
    theta : float, radians
    """
    ys, xs = np.nonzero(mask)
    cx, cy = xs.mean(), ys.mean()
    dx, dy = xs - cx, ys - cy
    mu20, mu02, mu11 = np.mean(dx * dx), np.mean(dy * dy), np.mean(dx * dy)
    theta = 0.5 * math.atan2(2.0 * mu11, mu20 - mu02)
    if order == 1:
        along = dx * math.cos(theta) + dy * math.sin(theta)
        if np.mean(along**3) < 0:
            theta += math.pi
    return np.array([cx, cy]), float(wrap_to_symmetry(theta, order))


def edge_axis(
    theta: float, edge_angles: np.ndarray, window: float = 0.3, iterations: int = 2
) -> float:
    """Refine a principal-axis angle with the part's edges that run nearly along it.

    The second moments of a mask are biased as an axis estimate wherever the silhouette
    is not symmetric about the axis: under perspective (a rectangle becomes a general
    quadrilateral), or where something covers one end. The part's long edges (a peg's
    sides, a tray's long walls) run along the projected axis in both cases, so the axis
    is moved to the circular mean direction of the edges within ``window`` of it.

    Parameters
    ----------
    theta : float
        Starting axis angle (from the moments), radians.
    edge_angles : array (N,)
        Undirected gradient angles of the part's edge points, radians (the edge tangent
        is perpendicular).
    window : float
        Half-width of the window of tangent directions used, radians.
    iterations : int
        Re-centre the window this many times.

    Returns
    -------
    theta : float, radians (unchanged when fewer than 5 edges fall in the window)
    """
    tangent = np.asarray(edge_angles, float) + math.pi / 2.0
    out = float(theta)
    for _ in range(iterations):
        d = np.mod(tangent - out + math.pi / 2.0, math.pi) - math.pi / 2.0
        sel = np.abs(d) < window
        if sel.sum() < 5:
            break
        out += float(np.mean(d[sel]))
    return out


def _farthest_points(xy: np.ndarray, n: int) -> np.ndarray:
    """Indices of ``n`` points spread over ``xy`` (N, 2) by farthest-point sampling."""
    if len(xy) <= n:
        return np.arange(len(xy))
    chosen = [int(np.argmax(np.linalg.norm(xy - xy.mean(axis=0), axis=1)))]
    d = np.linalg.norm(xy - xy[chosen[0]], axis=1)
    for _ in range(n - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(xy - xy[i], axis=1))
    return np.array(chosen)


def _subsample(n_have: int, n_want: int, rng: np.random.Generator) -> np.ndarray:
    if n_have <= n_want:
        return np.arange(n_have)
    return np.sort(rng.choice(n_have, size=n_want, replace=False))


def check_mask(mask, image_shape: tuple[int, ...], name: str = "mask") -> np.ndarray:
    """Return ``mask`` as an (H, W) bool array matching the image, or raise InputError."""
    m = np.asarray(mask)
    if m.shape != tuple(image_shape[:2]):
        raise InputError(
            None, f"mask shape {m.shape} does not match the image {tuple(image_shape[:2])}", name
        )
    m = m.astype(bool)
    if not m.any():
        raise InputError(None, "mask is empty: the part is not marked in the model view", name)
    return m


def learn_model(
    image: np.ndarray,
    mask,
    symmetry_order: int = 1,
    params: ModelParams | None = None,
    feature_params: FeatureParams | None = None,
    rng: np.random.Generator | None = None,
    features: ImageFeatures | None = None,
    center=None,
    theta0: float | None = None,
) -> AppearanceModel:
    """Learn a part's appearance model from one RGB view and a mask of the part.

    Parameters
    ----------
    image : array (H, W, 3) uint8
        The model view, RGB.
    mask : array (H, W) bool (or 0/nonzero)
        The part's visible pixels in ``image``.
    symmetry_order : int
        The part's in-plane symmetry order (for the reported angle).
    params, feature_params : optional
        Budgets and feature settings.
    rng : numpy Generator, optional
        For subsampling (default: seeded with 0).
    features : ImageFeatures, optional
        ``image``'s features if already computed with ``feature_params``.
    center : (x, y), optional
        The part's labelled centre in ``image``, pixels, if known otherwise (a point the
        user clicked, or carried over from another view); default the mask's centroid.
    theta0 : float, optional
        The image angle of the part's principal axis in ``image``, radians, if known
        otherwise; default the mask's major axis refined by its edges.

    Returns
    -------
    AppearanceModel
        The part's edge, gradient and colour points relative to its centre, with the mask,
        ``center`` and ``theta0`` of the model view.

    Raises
    ------
    InputError
        An empty mask, a mask of the wrong shape, or a part with fewer than
        ``params.min_edge_points`` edge points (nothing to localise it by).
    """
    p = params or ModelParams()
    fp = feature_params or (features.params if features is not None else FeatureParams())
    rng = rng or np.random.default_rng(0)
    check_image(image)
    m = check_mask(mask, image.shape)
    feats = features or compute_features(image, fp)
    if m.sum() < 9:
        raise InputError(None, f"mask has only {int(m.sum())} pixels; too small to model", "mask")
    given_center = center
    center, theta_m = principal_axis(m, symmetry_order)
    if given_center is not None:
        center = check_finite(given_center, "center", (2,))
    m8 = m.astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    near = cv2.dilate(m8, kernel) > 0  # the silhouette's edges lie on or just outside it
    inner = cv2.erode(m8, kernel) > 0
    if inner.sum() < 4:
        inner = m

    # edges
    ex, ey = feats.edge_xy[:, 0].astype(int), feats.edge_xy[:, 1].astype(int)
    on = near[ey, ex]
    if on.sum() < p.min_edge_points:
        raise InputError(
            None,
            f"the part shows only {int(on.sum())} edge points (need {p.min_edge_points}): "
            "too small, too blurred or too low in contrast to localise",
            "mask",
        )
    if theta0 is None:
        theta0 = edge_axis(theta_m, feats.edge_angle[on])
    theta0 = float(wrap_to_symmetry(theta0, symmetry_order))
    sel = np.flatnonzero(on)[_subsample(int(on.sum()), p.edge_points, rng)]
    e_xy = feats.edge_xy[sel].astype(np.float64)
    e_ang = feats.edge_angle[sel].astype(np.float64)
    e_self_c = sample_edges(feats, e_xy[:, 0], e_xy[:, 1], e_ang, fine=False)
    e_self_f = sample_edges(feats, e_xy[:, 0], e_xy[:, 1], e_ang, fine=True)

    # gradients inside the part
    strength = np.minimum(feats.magnitude / fp.gradient_ref, 1.0)
    gy, gx = np.nonzero(inner & (strength >= p.gradient_min))
    gsel = _subsample(len(gx), p.gradient_points, rng)
    g_xy = np.stack([gx[gsel], gy[gsel]], axis=1).astype(np.float64)
    g_ang = feats.direction[gy[gsel], gx[gsel]].astype(np.float64)
    g_self = sample_binned(feats.gradients, g_xy[:, 0], g_xy[:, 1], g_ang, 2 * np.pi)

    # colour
    cy_, cx_ = np.nonzero(inner)
    csel = _subsample(len(cx_), p.color_points, rng)
    c_xy = np.stack([cx_[csel], cy_[csel]], axis=1).astype(np.float64)
    c_lab = feats.lab[cy_[csel], cx_[csel]].astype(np.float32)

    w = np.array(p.weights, float) * [len(e_xy) > 0, len(g_xy) > 0, len(c_xy) > 0]
    w = w / w.sum()
    rows = np.flatnonzero(m.any(axis=1))
    cols = np.flatnonzero(m.any(axis=0))
    x0, x1, y0, y1 = cols[0], cols[-1] + 1, rows[0], rows[-1] + 1
    offsets = [e_xy - center, g_xy - center, c_xy - center]
    radius = float(max(np.linalg.norm(o, axis=1).max() for o in offsets if len(o)))
    e_off = (e_xy - center).astype(np.float32)
    return AppearanceModel(
        center=center,
        theta0=theta0,
        symmetry_order=int(symmetry_order),
        edge_xy=e_off,
        edge_angle=e_ang.astype(np.float32),
        edge_self_coarse=np.maximum(e_self_c, 0.05 * e_self_c.max()).astype(np.float32),
        edge_self_fine=np.maximum(e_self_f, 0.2 * e_self_f.max()).astype(np.float32),
        grad_xy=(g_xy - center).astype(np.float32),
        grad_angle=g_ang.astype(np.float32),
        grad_self=np.maximum(g_self, 0.05).astype(np.float32),
        color_xy=(c_xy - center).astype(np.float32),
        color_lab=c_lab,
        hough_index=_farthest_points(e_off, p.hough_points),
        edge_all_xy=(feats.edge_xy[on].astype(np.float64) - center).astype(np.float32),
        weights=w,
        color_sigma=float(p.color_sigma),
        radius=radius,
        mask=m[y0:y1, x0:x1].copy(),
        mask_origin=np.array([x0, y0], float),
        crop=image[y0:y1, x0:x1].copy(),
        feature_params=fp,
    )


def mask_from_box(image: np.ndarray, box, iterations: int = 5) -> np.ndarray:
    """A part's mask from a box drawn around it, refined by OpenCV's GrabCut.

    Parameters
    ----------
    image : array (H, W, 3) uint8
        RGB image.
    box : (x0, y0, x1, y1)
        ``xyxy`` box around the part, pixels; it must lie in the image and be at least
        4 pixels wide and high.
    iterations : int
        GrabCut iterations.

    Returns
    -------
    mask : array (H, W) bool
        The pixels GrabCut labels (probable) foreground.

    Raises
    ------
    InputError
        A malformed, degenerate or out-of-image box, or a box in which GrabCut finds no
        foreground.
    """
    check_image(image)
    b = check_box(box)
    h, w = image.shape[:2]
    x0, y0 = max(0, round(b[0])), max(0, round(b[1]))
    x1, y1 = min(w, round(b[2])), min(h, round(b[3]))
    if x1 - x0 < 4 or y1 - y0 < 4:
        raise InputError(
            None, f"box {b.tolist()} is too small or outside the {w} x {h} image", "box"
        )
    gc = np.zeros((h, w), np.uint8)
    bgd = np.zeros((1, 65), np.float64)
    fgd = np.zeros((1, 65), np.float64)
    cv2.grabCut(
        cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
        gc,
        (x0, y0, x1 - x0, y1 - y0),
        bgd,
        fgd,
        iterations,
        cv2.GC_INIT_WITH_RECT,
    )
    out = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    if not out.any():
        raise InputError(None, f"GrabCut found no foreground in box {b.tolist()}", "box")
    return out
