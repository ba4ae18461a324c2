"""Pose proposals: edge-point pairings voting in a Hough accumulator over
``(x, y, alpha, scale)``, its local maxima, and the suppression of near-duplicate poses.

The accumulator is NumPy because OpenCV's Hough transforms are for lines and circles only
and its generalised Hough (``GeneralizedHoughGuil``) takes a template image rather than
weighted feature sets, with no access to its accumulator.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from taskverify.extraction.features import ImageFeatures
from taskverify.extraction.model import AppearanceModel
from taskverify.extraction.scoring import POSE_DIM, TWO_PI
from taskverify.geometry.angles import angular_distance

if TYPE_CHECKING:
    from taskverify.extraction.pose import SearchParams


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


def suppress_poses(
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
