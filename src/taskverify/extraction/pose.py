"""Probabilistic appearance-based pose estimation in the image plane (PAPE, paper II-A).

A pose is ``(x, y, alpha, scale, u, v)``: where the model's centre lands (pixels), the
rotation from the model view (radians, unwrapped), the scale, and a small area-preserving
deformation in the part's axis frame, ``[[exp(u), v], [0, exp(-u)]]`` (a stretch along the
axis and a shear across it): the change of a 3-D part's silhouette when it turns out of
the image plane (a square peg turning about its axis shows a wider face, a tray seen from
another side is foreshortened differently). The deformation keeps the axis direction, so
the part's reported angle is ``theta = theta0 + alpha`` wrapped to its symmetry period.
Hough proposals are similarity transforms (``u = v = 0``, or the tracker's current
deformation); the refinement and the tracker estimate all six, with a Gaussian prior that
keeps the deformation small (``SearchParams.shape_sigma``).

The estimate reads as the method:

1. **proposals** (:func:`hough_proposals`): each pairing of a model edge point with an
   image edge point fixes the rotation (up to pi, edges being undirected) and, for each
   scale, the translation; the pairings vote in an ``(x, y, alpha, scale)`` accumulator;
2. **scoring** (:func:`score_poses`): the kernel correlation of the transformed model with
   the image's feature densities, relative to the model's self-match (truncated per point,
   so partial occlusion costs only the occluded share);
3. **refinement** (:func:`anneal`): annealed importance resampling of particles around the
   proposals, from the coarse to the fine kernel, ending in a mean-shift step;
4. **result** (:class:`PoseEstimate`): the best pose, the other modes (the symmetric poses
   of a symmetric part), the normalised score and the covariance of the annealed
   posterior ``p(pose) ~ exp(beta * score)``.

The accumulator and the resampler are NumPy because OpenCV's Hough transforms are for
lines and circles only and its generalised Hough (``GeneralizedHoughGuil``) takes a
template image rather than weighted feature sets, with no access to its accumulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from taskverify.extraction.features import (
    ImageFeatures,
    sample_bilinear,
    sample_binned,
    sample_edges,
)
from taskverify.extraction.model import AppearanceModel
from taskverify.geometry.angles import angular_distance, wrap_angle, wrap_to_symmetry

TWO_PI = 2.0 * math.pi
POSE_DIM = 6  # x, y, alpha, scale, u, v


def identity_pose(model: AppearanceModel) -> np.ndarray:
    """The model view's own pose: centre at the labelled centre, no rotation, scale 1."""
    return np.array([model.center[0], model.center[1], 0.0, 1.0, 0.0, 0.0])


@dataclass(frozen=True)
class SearchParams:
    """Search settings (taken from :class:`ExtractConfig`).

    Attributes
    ----------
    particles : int
        Particles of the refinement (and of the tracker).
    proposals : int
        Hough proposals scored per search.
    scales : tuple of float
        Scales the proposals consider (relative to the model view).
    hough_cell_px : float
        Translation cell of the Hough accumulator, pixels.
    hough_angle_bins : int
        Rotation bins of the accumulator over the full circle.
    hough_image_points : int
        At most this many image edge points vote (a random subset).
    seeds : int
        Distinct proposals refined separately in a global search (the candidate modes).
    anneal_sigma : tuple of (float, float, float, float, float)
        Per refinement stage, the perturbation of ``(x and y px, alpha rad, log scale,
        u, v)``.
    anneal_beta : tuple of float
        Per stage, the inverse temperature of the resampling weights ``exp(beta score)``.
    posterior_beta : float
        Inverse temperature of the reported posterior (its covariance).
    mode_ratio : float
        A refined pose is a mode if its score is at least this fraction of the best.
    polish : int
        At most this many candidate modes get a final refinement with all particles.
    min_contrast : float
        A detection must beat the background level around it by this much (see
        :func:`background_score`), else it is flagged lost.
    shape_sigma, shape_weight : float
        The deformation prior: a pose gives up ``shape_weight * (u**2 + v**2) /
        shape_sigma**2`` of its score.
    """

    particles: int = 200
    proposals: int = 200
    scales: tuple[float, ...] = (0.7, 0.8, 0.9, 1.0, 1.12, 1.25, 1.4)
    hough_cell_px: float = 4.0
    hough_angle_bins: int = 36
    hough_image_points: int = 1500
    seeds: int = 6
    anneal_sigma: tuple[tuple[float, ...], ...] = (
        (2.0, 0.05, 0.03, 0.0, 0.0),
        (0.8, 0.02, 0.012, 0.01, 0.01),
        (0.3, 0.007, 0.005, 0.005, 0.005),
        (0.12, 0.003, 0.002, 0.002, 0.002),
    )
    anneal_beta: tuple[float, ...] = (20.0, 40.0, 80.0, 160.0)
    posterior_beta: float = 200.0
    mode_ratio: float = 0.8
    polish: int = 3
    min_contrast: float = 0.1
    shape_sigma: float = 0.3
    shape_weight: float = 0.05


@dataclass(frozen=True)
class Mode:
    """One mode of the pose posterior: ``pose`` (6,) as in the module docstring, its score."""

    pose: np.ndarray
    score: float


@dataclass(frozen=True)
class PoseEstimate:
    """The result of a pose search in one image.

    Attributes
    ----------
    pose : array (6,)
        Best ``(x, y, alpha, scale, u, v)``: centre (pixels), rotation from the model view
        (radians), scale, deformation (see the module docstring).
    theta : float
        Image angle of the part's principal axis, radians, wrapped to its symmetry order.
    score : float
        Detection score: the kernel correlation normalised by the model's self-match (1 is
        a perfect match; about 0 no evidence).
    covariance : array (6, 6)
        Covariance of ``(x, y, alpha, log scale, u, v)`` under the annealed posterior.
    modes : list of Mode
        Distinct modes, best first (the first is ``pose``); several for a symmetric part.
    lost : bool
        True when ``score`` is below the caller's threshold, or does not stand out from
        the ``background``.
    background : float
        The score the model gets around the found pose, off the part (the 90th
        percentile over shifted and turned copies of the pose, see
        :func:`background_score`): how well clutter alone matches.
    """

    pose: np.ndarray
    theta: float
    score: float
    covariance: np.ndarray
    modes: list[Mode] = field(default_factory=list)
    lost: bool = False
    background: float = 0.0

    @property
    def contrast(self) -> float:
        """``score - background``: how clearly the part stands out from its surroundings."""
        return float(self.score - self.background)

    @property
    def x(self) -> float:
        return float(self.pose[0])

    @property
    def y(self) -> float:
        return float(self.pose[1])

    @property
    def scale(self) -> float:
        return float(self.pose[3])


def _transform(
    model: AppearanceModel, offsets_ax: np.ndarray, poses: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Model offsets in the axis frame (N, 2) moved by poses (P, 6) -> image x, y (P, N)."""
    ox, oy = offsets_ax[None, :, 0], offsets_ax[None, :, 1]
    u, v = poses[:, 4:5], poses[:, 5:6]
    if np.any(u) or np.any(v):
        ox, oy = np.exp(u) * ox + v * oy, np.exp(-u) * oy
    ang = poses[:, 2:3] + model.theta0
    c = np.cos(ang) * poses[:, 3:4]
    s = np.sin(ang) * poses[:, 3:4]
    return poses[:, 0:1] + c * ox - s * oy, poses[:, 1:2] + s * ox + c * oy


def _normal_angle(model: AppearanceModel, beta: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Image angle (P, N) of model normals at axis-frame angles ``beta`` (N,) under poses.

    Normals map by the inverse transpose of the deformation,
    ``[[exp(-u), 0], [-v, exp(u)]]``, then rotate with the pose.
    """
    u, v = poses[:, 4:5], poses[:, 5:6]
    base = poses[:, 2:3] + model.theta0
    if not (np.any(u) or np.any(v)):
        return beta[None] + base
    cb, sb = np.cos(beta)[None], np.sin(beta)[None]
    return np.arctan2(-v * cb + np.exp(u) * sb, np.exp(-u) * cb) + base


def score_poses(
    model: AppearanceModel, feats: ImageFeatures, poses: np.ndarray, fine: bool = True
) -> np.ndarray:
    """Normalised kernel-correlation score of the model at each pose.

    Parameters
    ----------
    model : AppearanceModel
    feats : ImageFeatures
        The image's features (same :class:`FeatureParams` as the model's).
    poses : array (P, 6)
        Poses (see the module docstring).
    fine : bool
        Use the fine edge kernel (refinement) rather than the coarse one (search).

    Returns
    -------
    scores : array (P,)
        Weighted mean over the model's points of each point's truncated density ratio
        (edges, gradients) or colour kernel, divided by the self-match; in [0, 1].
    """
    poses = np.asarray(poses, np.float64).reshape(-1, POSE_DIM)
    w = model.weights
    terms = []
    if w[0] > 0:
        x, y = _transform(model, model.edge_ax, poses)
        ref = model.edge_self_fine if fine else model.edge_self_coarse
        v = sample_edges(feats, x, y, _normal_angle(model, model.edge_beta, poses), fine)
        terms.append((w[0], np.minimum(v / ref, 1.0).mean(axis=1)))
    if w[1] > 0:
        x, y = _transform(model, model.grad_ax, poses)
        ang = _normal_angle(model, model.grad_beta, poses)
        v = sample_binned(feats.gradients, x, y, ang, TWO_PI)
        terms.append((w[1], np.minimum(v / model.grad_self, 1.0).mean(axis=1)))
    if w[2] > 0:
        x, y = _transform(model, model.color_ax, poses)
        lab, inside = sample_bilinear(feats.lab, x, y)
        sq = (lab - model.color_lab[None]) ** 2
        d2 = sq[..., 0] + sq[..., 1] + sq[..., 2]  # = np.sum(axis=2), 10x faster on 3
        k = np.exp(-d2 / (2.0 * model.color_sigma**2)) * inside
        terms.append((w[2], k.mean(axis=1)))
    # weighted geometric mean: as the arithmetic one when the terms agree (a part partly
    # hidden loses the same share of each), but a shape of the wrong colour, or a colour
    # without the shape, scores low
    log = sum(wk * np.log(np.maximum(t, 1e-3)) for wk, t in terms)
    return np.exp(log) / model.self_score


def hough_proposals(
    model: AppearanceModel,
    feats: ImageFeatures,
    params: SearchParams,
    rng: np.random.Generator,
    n: int | None = None,
    center=None,
    radius: float | None = None,
    scales: tuple[float, ...] | None = None,
    alpha_range: tuple[float, float] | None = None,
    shape: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Pose proposals from edge-point pairings voting in a Hough accumulator.

    Parameters
    ----------
    model, feats : the model and the image's features
    params : SearchParams
    rng : numpy Generator
        Picks the voting subset of image edge points when there are too many.
    n : int, optional
        Proposals to return (default ``params.proposals``).
    center : (x, y), optional
        Only centres within ``radius`` pixels of this point are voted for (tracking).
    radius : float, optional
    scales : tuple of float, optional
        Scales to vote for (default ``params.scales``).
    alpha_range : (centre, half-width), optional
        Only rotations within ``half-width`` radians of ``centre`` are voted for.
    shape : (u, v)
        The deformation given to the proposals (the votes are for similarity poses).

    Returns
    -------
    poses : array (K, 6), K <= n
        Poses at accumulator cell centres, most votes first, with duplicates
        (neighbouring cells) suppressed. Empty when nothing votes.
    """
    n = params.proposals if n is None else n
    scales = np.asarray(scales or params.scales, float)
    q, psi = feats.edge_xy, feats.edge_angle
    r = model.edge_xy[model.hough_index].astype(np.float64)
    phi = model.edge_angle[model.hough_index].astype(np.float64)
    reach = model.radius * scales.max() + 2.0
    if center is not None:
        cx0, cy0 = float(center[0]), float(center[1])
        keep = np.hypot(q[:, 0] - cx0, q[:, 1] - cy0) <= (radius or 0.0) + reach
        q, psi = q[keep], psi[keep]
    if len(q) == 0 or len(r) == 0:
        return np.zeros((0, POSE_DIM))
    if len(q) > params.hough_image_points:
        pick = rng.choice(len(q), size=params.hough_image_points, replace=False)
        q, psi = q[pick], psi[pick]
    na = params.hough_angle_bins
    if alpha_range is None:
        qx = q[:, 0].astype(np.float64)[None, :]
        qy = q[:, 1].astype(np.float64)[None, :]
        dphi = psi[None, :].astype(np.float64) - phi[:, None]  # (M, J)
        alpha = np.concatenate([dphi, dphi + np.pi])  # undirected: two rotations per pairing
        rx = np.concatenate([r[:, 0], r[:, 0]])[:, None]
        ry = np.concatenate([r[:, 1], r[:, 1]])[:, None]
        alpha = np.mod(alpha, TWO_PI)
    else:
        m, j, alpha = _pairings_in_range(phi, psi.astype(np.float64), alpha_range)
        rx, ry = r[m, 0], r[m, 1]
        qx, qy = q[j, 0].astype(np.float64), q[j, 1].astype(np.float64)
    ia = np.minimum((alpha * (na / TWO_PI)).astype(np.int64), na - 1)
    ca, sa = np.cos(alpha), np.sin(alpha)
    rot_x = ca * rx - sa * ry  # (2M, J), or the pairings in range
    rot_y = sa * rx + ca * ry
    cell = params.hough_cell_px
    if center is None:
        x_lo, y_lo, x_hi, y_hi = -0.5, -0.5, feats.width - 0.5, feats.height - 0.5
    else:
        rad = radius or 0.0
        x_lo, y_lo, x_hi, y_hi = cx0 - rad, cy0 - rad, cx0 + rad, cy0 + rad
    wc = max(1, math.ceil((x_hi - x_lo) / cell))
    hc = max(1, math.ceil((y_hi - y_lo) / cell))
    flat_all = []
    for k, s in enumerate(scales):
        ix = np.floor((qx - s * rot_x - x_lo) / cell).astype(np.int64)
        iy = np.floor((qy - s * rot_y - y_lo) / cell).astype(np.int64)
        ok = (ix >= 0) & (iy >= 0) & (ix < wc) & (iy < hc)
        flat_all.append(((k * na + ia[ok]) * hc + iy[ok]) * wc + ix[ok])
    flat = np.concatenate(flat_all)
    if flat.size == 0:
        return np.zeros((0, POSE_DIM))
    acc = np.bincount(flat, minlength=len(scales) * na * hc * wc)
    cells = _local_maxima(acc, (len(scales), na, hc, wc), 6 * n)[:n]
    ix = cells % wc
    iy = (cells // wc) % hc
    ia_ = (cells // (wc * hc)) % na
    ik = cells // (wc * hc * na)
    return np.stack(
        [
            x_lo + (ix + 0.5) * cell,
            y_lo + (iy + 0.5) * cell,
            (ia_ + 0.5) * (TWO_PI / na),
            scales[ik],
            np.full(len(cells), float(shape[0])),
            np.full(len(cells), float(shape[1])),
        ],
        axis=1,
    )


def _pairings_in_range(
    phi: np.ndarray, psi: np.ndarray, alpha_range: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (model point, image point) pairings whose rotation is within ``alpha_range``.

    A pairing of model edge angle ``phi[m]`` with image edge angle ``psi[j]`` votes for
    the rotations ``mod(psi[j] - phi[m] (+ pi), 2 pi)``. Rather than computing all
    ``2 M J`` of them and keeping the few in range (a tracking window's range is a tenth
    of the circle), each model point's candidates are looked up among the sorted image
    angles, with a margin, and then tested exactly as every pairing would be: the same
    rotations, the same votes, at a fraction of the cost.

    Returns
    -------
    m, j : int arrays (K,)
        Model and image point indices of the pairings (each pairing's two rotations are
        separate entries).
    alpha : array (K,)
        Their rotations in ``[0, 2 pi)``.
    """
    centre, half = float(alpha_range[0]), float(alpha_range[1])
    whole = half + 1e-6 >= math.pi  # the whole circle: every pairing is a candidate
    if whole:
        all_m = np.repeat(np.arange(len(phi)), len(psi))
        all_j = np.tile(np.arange(len(psi)), len(phi))
    else:
        order = np.argsort(np.mod(psi, TWO_PI), kind="stable")
        key = np.mod(psi, TWO_PI)[order]
        ext = np.concatenate([key - TWO_PI, key, key + TWO_PI])  # sorted, wraps the circle
        ext_j = np.concatenate([order, order, order])
    m_all, j_all, a_all = [], [], []
    for flip in (0.0, math.pi):
        if whole:
            m_c, j_c = all_m, all_j
        else:
            # psi near phi + centre - flip (mod 2 pi); the margin covers any rounding
            t = np.mod(phi + centre - flip, TWO_PI)
            lo = np.searchsorted(ext, t - half - 1e-6, side="left")
            hi = np.searchsorted(ext, t + half + 1e-6, side="right")
            counts = hi - lo
            m_c = np.repeat(np.arange(len(phi)), counts)
            start = np.repeat(lo - np.cumsum(counts) + counts, counts)
            j_c = ext_j[start + np.arange(len(m_c))]
        d = psi[j_c] - phi[m_c]  # as the full computation: psi - phi, then + pi
        a = np.mod(d + flip if flip else d, TWO_PI)
        ok = angular_distance(a, centre) <= half
        m_all.append(m_c[ok])
        j_all.append(j_c[ok])
        a_all.append(a[ok])
    return np.concatenate(m_all), np.concatenate(j_all), np.concatenate(a_all)


def _local_maxima(acc: np.ndarray, shape: tuple[int, int, int, int], top: int) -> np.ndarray:
    """Flat indices of the accumulator's best cells that are local maxima, most votes first.

    Among the ``top`` cells with the most votes, keeps those no neighbour (within one cell
    in scale, rotation (circular), y and x) out-votes; ties keep the lower index.
    """
    nz = int(np.count_nonzero(acc))
    top = min(top, nz)
    if top == 0:
        return np.zeros(0, np.int64)
    if acc.size <= 300_000:  # small (a tracking window): one maximum filter is cheaper
        from scipy.ndimage import maximum_filter

        a4 = acc.reshape(shape)
        peak = a4 == maximum_filter(a4, size=3, mode=("nearest", "wrap", "nearest", "nearest"))
        cand = np.flatnonzero(peak.ravel() & (acc > 0))
        return cand[np.argsort(-acc[cand], kind="stable")][:top]
    cells = np.argpartition(-acc, top - 1)[:top] if top < acc.size else np.arange(acc.size)
    cells = cells[np.argsort(-acc[cells], kind="stable")]
    ns, na, nh, nw = shape
    k, rem = np.divmod(cells, na * nh * nw)
    a, rem = np.divmod(rem, nh * nw)
    y, x = np.divmod(rem, nw)
    keep = np.ones(len(cells), bool)
    v = acc[cells]
    for dk in (-1, 0, 1):
        kk = k + dk
        for da in (-1, 0, 1):
            aa = (a + da) % na
            for dy in (-1, 0, 1):
                yy = y + dy
                for dx in (-1, 0, 1):
                    if dk == da == dy == dx == 0:
                        continue
                    xx = x + dx
                    ok = (kk >= 0) & (kk < ns) & (yy >= 0) & (yy < nh) & (xx >= 0) & (xx < nw)
                    j = ((np.clip(kk, 0, ns - 1) * na + aa) * nh + np.clip(yy, 0, nh - 1)) * nw
                    j = j + np.clip(xx, 0, nw - 1)
                    nv = np.where(ok, acc[j], -1)
                    keep &= (nv < v) | ((nv == v) & (j > cells))
    return cells[keep]


def _suppress(
    poses: np.ndarray, n: int, d_xy: float, d_alpha: float, d_log_scale: float = 0.07
) -> np.ndarray:
    """Greedy non-maximum suppression of poses sorted best first; keep at most ``n``."""
    kept: list[int] = []
    for i in range(len(poses)):
        p = poses[i]
        dup = False
        for j in kept:
            q = poses[j]
            if (
                abs(p[0] - q[0]) <= d_xy
                and abs(p[1] - q[1]) <= d_xy
                and abs((p[2] - q[2] + math.pi) % TWO_PI - math.pi) <= d_alpha
                and abs(math.log(p[3] / q[3])) <= d_log_scale
            ):
                dup = True
                break
        if not dup:
            kept.append(i)
            if len(kept) >= n:
                break
    return poses[kept]


def systematic_resample(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` draws from ``weights`` (any non-negative, not all zero), low variance.

    NumPy has no systematic (low-variance) resampler; ``rng.choice`` is multinomial, which
    loses particles needlessly at every step.
    """
    w = np.asarray(weights, float)
    c = np.cumsum(w / w.sum())
    c[-1] = 1.0
    u = (rng.random() + np.arange(n)) / n
    return np.searchsorted(c, u, side="left")


def perturb(poses: np.ndarray, sigma, rng: np.random.Generator) -> np.ndarray:
    """Gaussian moves of poses (P, 6).

    ``sigma`` = ``(x and y px, alpha rad, log scale[, u, v])``; without the last two the
    deformation is left as it is.
    """
    out = poses.copy()
    n = len(poses)
    out[:, 0:2] += rng.normal(0.0, sigma[0], (n, 2))
    out[:, 2] += rng.normal(0.0, sigma[1], n)
    out[:, 3] *= np.exp(rng.normal(0.0, sigma[2], n))
    if len(sigma) > 3:
        out[:, 4] += rng.normal(0.0, sigma[3], n)
        out[:, 5] += rng.normal(0.0, sigma[4], n)
    return out


@dataclass(frozen=True)
class MotionPrior:
    """A Gaussian prior on the pose (the tracker's prediction), as a score penalty.

    The objective maximised is ``score - weight * d2`` with ``d2`` the squared Mahalanobis
    distance of ``(x, y, alpha, log scale, u, v)`` from ``mean`` under the per-axis
    standard deviations ``sigma = (xy px, alpha rad, log scale, u, v)``: the log-posterior
    of a Gaussian
    motion model, with ``weight`` the ratio of the likelihood's temperature to the
    prior's. It keeps the estimate where the motion model puts it along directions the
    image does not fix (a part mostly hidden), and costs nothing where it does.
    """

    mean: np.ndarray
    sigma: tuple[float, ...]
    weight: float

    def penalty(self, poses: np.ndarray) -> np.ndarray:
        m, (sxy, sa, ss, su, sv) = self.mean, self.sigma
        d2 = ((poses[:, 0] - m[0]) ** 2 + (poses[:, 1] - m[1]) ** 2) / sxy**2
        d2 = d2 + (wrap_angle(poses[:, 2] - m[2]) / sa) ** 2
        d2 = d2 + (np.log(poses[:, 3] / m[3]) / ss) ** 2
        d2 = d2 + ((poses[:, 4] - m[4]) / su) ** 2 + ((poses[:, 5] - m[5]) / sv) ** 2
        return self.weight * d2


def shape_penalty(poses: np.ndarray, params: SearchParams) -> np.ndarray:
    """The deformation prior's cost per pose (P,), in score units."""
    return params.shape_weight * (poses[:, 4] ** 2 + poses[:, 5] ** 2) / params.shape_sigma**2


def _objective(model, feats, poses, fine, prior, params):
    s = score_poses(model, feats, poses, fine=fine)
    o = s - shape_penalty(poses, params)
    return (o if prior is None else o - prior.penalty(poses)), s


def anneal(
    model: AppearanceModel,
    feats: ImageFeatures,
    particles: np.ndarray,
    params: SearchParams,
    rng: np.random.Generator,
    stages: int | None = None,
    first_scored: np.ndarray | None = None,
    start: int = 0,
    prior: MotionPrior | None = None,
    deform: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Annealed importance resampling from the particles, coarse kernel first.

    Each stage resamples by ``exp(beta * objective)``, perturbs with that stage's sigma
    and re-scores; the best particle ever seen is kept (elitism). The result is the best
    particle, improved by a mean-shift step (the posterior-weighted mean of the last
    stage's particles) when that does better. The objective is the score, minus the
    ``prior``'s penalty when one is given.

    Parameters
    ----------
    particles : array (P, 6)
        Starting poses.
    stages : int, optional
        Use only the first ``stages`` stages of the schedule.
    first_scored : array (P,), optional
        Objective values of ``particles`` if already computed (with the coarse kernel
        when ``start`` is 0).
    start : int
        Begin at this stage of the schedule (a polish of a pose already close).
    prior : MotionPrior, optional
    deform : bool
        Refine the deformation ``(u, v)`` too (else it is kept as it is).

    Returns
    -------
    best : array (6,)
    particles : array (P, 6), the last stage's particles
    scores : array (P,), their objective values (fine kernel)
    best_score : float
        The best pose's score (without the prior's penalty).
    """
    end = stages or len(params.anneal_sigma)
    sig = params.anneal_sigma[start:end]
    betas = params.anneal_beta[start:end]
    n = len(particles)
    P = np.asarray(particles, float).copy()
    S = first_scored
    if S is None:
        S, _ = _objective(model, feats, P, start > 0, prior, params)
    best, best_o, best_s = P[int(np.argmax(S))].copy(), -np.inf, 0.0
    have_fine = False
    if start > 0:
        i = int(np.argmax(S))
        best_o, best_s = float(S[i]), float(score_poses(model, feats, P[i : i + 1])[0])
        have_fine = True
    for st, (sg, beta) in enumerate(zip(sig, betas, strict=True), start=start):
        idx = systematic_resample(np.exp(beta * (S - S.max())), n, rng)
        P = perturb(P[idx], sg if deform else sg[:3], rng)
        fine = st > 0
        if have_fine:
            P[0] = best
        S, raw = _objective(model, feats, P, fine, prior, params)
        if fine:
            i = int(np.argmax(S))
            if S[i] > best_o:
                best, best_o, best_s = P[i].copy(), float(S[i]), float(raw[i])
            have_fine = True
    if not have_fine:  # a coarse-only schedule: rescore with the fine kernel
        S, raw = _objective(model, feats, P, True, prior, params)
        i = int(np.argmax(S))
        best, best_o, best_s = P[i].copy(), float(S[i]), float(raw[i])
    w = np.exp(params.posterior_beta * (S - S.max()))
    mean = _weighted_mean(P, w)
    mo, ms = _objective(model, feats, mean[None], True, prior, params)
    if mo[0] > best_o:
        best, best_s = mean, float(ms[0])
    return best, P, S, best_s


def _weighted_mean(poses: np.ndarray, w: np.ndarray) -> np.ndarray:
    w = w / w.sum()
    a0 = poses[int(np.argmax(w)), 2]
    da = wrap_angle(poses[:, 2] - a0)
    return np.array(
        [
            np.sum(w * poses[:, 0]),
            np.sum(w * poses[:, 1]),
            a0 + np.sum(w * da),
            math.exp(np.sum(w * np.log(poses[:, 3]))),
            np.sum(w * poses[:, 4]),
            np.sum(w * poses[:, 5]),
        ]
    )


def posterior_covariance(
    poses: np.ndarray, scores: np.ndarray, center: np.ndarray, beta: float
) -> np.ndarray:
    """Covariance (6, 6) of ``(x, y, alpha, log scale, u, v)`` under ``exp(beta score)``.

    Angles are taken relative to ``center``'s (wrapped), so the covariance is meaningful
    across the +-pi seam.
    """
    w = np.exp(beta * (scores - scores.max()))
    w = w / w.sum()
    d = np.stack(
        [
            poses[:, 0] - center[0],
            poses[:, 1] - center[1],
            wrap_angle(poses[:, 2] - center[2]),
            np.log(poses[:, 3] / center[3]),
            poses[:, 4] - center[4],
            poses[:, 5] - center[5],
        ],
        axis=1,
    )
    mu = w @ d
    dd = d - mu
    return (dd * w[:, None]).T @ dd + np.diag([1e-4, 1e-4, 1e-8, 1e-8, 1e-8, 1e-8])


def background_score(
    model: AppearanceModel,
    feats: ImageFeatures,
    pose: np.ndarray,
    rng: np.random.Generator,
    n: int = 48,
) -> float:
    """How well the model matches the surroundings of ``pose``, off the part.

    Scores ``n`` copies of the pose moved 1.2 to 3 model radii away in random directions
    (half of them also turned by a random angle) whose centres stay in the image, and
    returns their 90th-percentile score: the level a match must clear to be a detection
    rather than clutter.
    """
    r = model.radius * float(pose[3])
    d = rng.uniform(1.2 * r, 3.0 * r, n)
    a = rng.uniform(0.0, TWO_PI, n)
    P = np.repeat(np.asarray(pose, float)[None], n, axis=0)
    P[:, 0] += d * np.cos(a)
    P[:, 1] += d * np.sin(a)
    P[n // 2 :, 2] += rng.uniform(0.0, TWO_PI, n - n // 2)
    inside = (P[:, 0] >= 0) & (P[:, 0] < feats.width) & (P[:, 1] >= 0) & (P[:, 1] < feats.height)
    if inside.sum() < 4:
        return 0.0
    return float(np.percentile(score_poses(model, feats, P[inside]), 90))


def make_estimate(
    model: AppearanceModel,
    best: np.ndarray,
    score: float,
    particles,
    scores,
    params: SearchParams,
    lost_score: float,
    modes: list[Mode] | None = None,
    feats: ImageFeatures | None = None,
    rng: np.random.Generator | None = None,
) -> PoseEstimate:
    """Assemble a :class:`PoseEstimate` from a refined pose and its particle cloud.

    With ``feats`` (and ``rng``) the background level is measured and a score that does
    not clear it by ``params.min_contrast`` is flagged lost too.
    """
    best = np.asarray(best, float).copy()
    best[2] = float(wrap_angle(best[2]))
    theta = float(wrap_to_symmetry(model.theta0 + best[2], model.symmetry_order))
    cov = posterior_covariance(
        np.asarray(particles), np.asarray(scores), best, params.posterior_beta
    )
    bg = 0.0
    if feats is not None:
        bg = background_score(model, feats, best, rng or np.random.default_rng(0))
    lost = score < lost_score or (feats is not None and score - bg < params.min_contrast)
    return PoseEstimate(
        pose=best,
        theta=theta,
        score=float(score),
        covariance=cov,
        modes=modes if modes is not None else [Mode(best, float(score))],
        lost=bool(lost),
        background=bg,
    )


def estimate_pose(
    model: AppearanceModel,
    feats: ImageFeatures,
    params: SearchParams | None = None,
    rng: np.random.Generator | None = None,
    lost_score: float = 0.3,
    center=None,
    radius: float | None = None,
    scales: tuple[float, ...] | None = None,
) -> PoseEstimate:
    """Find the part in an image: proposals, scoring, refinement of several seeds, modes.

    Parameters
    ----------
    model : AppearanceModel
    feats : ImageFeatures
        Features of the image to search (same feature settings as the model).
    params : SearchParams, optional
    rng : numpy Generator, optional (default seeded with 0)
    lost_score : float
        Below this normalised score the estimate is flagged ``lost``.
    center, radius : optional
        Restrict the search to centres within ``radius`` pixels of ``center``.
    scales : tuple of float, optional
        Scales to search (default ``params.scales``).

    Returns
    -------
    PoseEstimate
        With ``lost`` set (and a meaningless pose) when nothing in the image matches.
    """
    params = params or SearchParams()
    rng = rng or np.random.default_rng(0)
    props = hough_proposals(model, feats, params, rng, center=center, radius=radius, scales=scales)
    if len(props) == 0:
        at = np.array([feats.width / 2.0, feats.height / 2.0, 0.0, 1.0, 0.0, 0.0])
        return make_estimate(model, at, 0.0, at[None], np.zeros(1), params, lost_score)
    coarse = score_poses(model, feats, props, fine=False)
    order = np.argsort(-coarse, kind="stable")
    seeds = _suppress(props[order], params.seeds, 6.0, 0.25, 0.1)
    per_seed = max(32, 2 * params.particles // max(1, len(seeds)))
    results = []
    for seed in seeds:
        start = perturb(np.repeat(seed[None], per_seed, axis=0), params.anneal_sigma[0], rng)
        start[0] = seed
        best, P, S, s = anneal(model, feats, start, params, rng, deform=False)
        results.append((s, best, P, S))
    results.sort(key=lambda r: -r[0])
    # polish the candidate modes (the best and any close to it) with all the particles
    top = results[0][0]
    for j, (s0, b0, _, _) in enumerate(results[: params.polish]):
        if s0 < 0.9 * params.mode_ratio * top:
            continue
        polish = perturb(np.repeat(b0[None], params.particles, axis=0), params.anneal_sigma[1], rng)
        polish[0] = b0
        best, P, S, s = anneal(model, feats, polish, params, rng, start=1)
        if s >= s0:
            results[j] = (s, best, P, S)
    results.sort(key=lambda r: -r[0])
    modes: list[Mode] = []
    for s, best, _, _ in results:
        if s < params.mode_ratio * results[0][0]:
            continue
        if any(
            np.hypot(*(best[:2] - m.pose[:2])) < 4.0 and angular_distance(best[2], m.pose[2]) < 0.15
            for m in modes
        ):
            continue
        b = best.copy()
        b[2] = float(wrap_angle(b[2]))
        modes.append(Mode(b, float(s)))
    s, best, P, S = results[0]
    return make_estimate(model, best, s, P, S, params, lost_score, modes, feats, rng)
