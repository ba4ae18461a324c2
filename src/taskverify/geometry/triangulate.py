"""Triangulation of points seen by two or more calibrated cameras (pure NumPy).

Linear DLT on normalised image coordinates, then a batched Levenberg-Marquardt refinement of
the pixel reprojection error. The refinement is written here rather than taken from
``scipy.optimize.least_squares`` because that solves one problem per call: a trajectory has
hundreds of independent 3-parameter problems, which vectorise into a few NumPy operations.
OpenCV's ``cv2.triangulatePoints`` is two-view DLT only, without refinement or missing views.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from taskverify.geometry.camera import PinholeCamera


def triangulate_dlt(cameras: Sequence[PinholeCamera], pixels) -> np.ndarray:
    """Linear (DLT) triangulation.

    Parameters
    ----------
    cameras : sequence of PinholeCamera, length C >= 2
    pixels : array, shape (C, N, 2) or (C, 2)
        Observations per camera, pixels; NaN marks a point a camera did not see.

    Returns
    -------
    points : array, shape (N, 3) or (3,), metres; NaN where fewer than two views saw it.
    """
    uv, single = _check(cameras, pixels)
    C, N, _ = uv.shape
    rows = np.zeros((N, 2 * C, 4))
    for c, cam in enumerate(cameras):
        ones = np.ones((N, 1))
        xn = np.concatenate([uv[c], ones], axis=1) @ np.linalg.inv(cam.K).T  # normalised
        Rt = np.hstack([cam.R, cam.t[:, None]])
        seen = np.all(np.isfinite(xn), axis=1)
        xn = np.where(seen[:, None], xn, 0.0)
        rows[:, 2 * c] = xn[:, :1] * Rt[2] - Rt[0]
        rows[:, 2 * c + 1] = xn[:, 1:2] * Rt[2] - Rt[1]
        rows[~seen, 2 * c : 2 * c + 2] = 0.0
    _, _, vt = np.linalg.svd(rows)
    X = vt[:, -1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        pts = X[:, :3] / X[:, 3:4]
    pts[_n_views(uv) < 2] = np.nan
    return pts[0] if single else pts


def reprojection_error(cameras: Sequence[PinholeCamera], points, pixels) -> np.ndarray:
    """RMS pixel reprojection error per point over the views that saw it, shape (N,)."""
    uv, single = _check(cameras, pixels)
    pts = np.atleast_2d(np.asarray(points, float))
    res = np.stack([cam.project(pts) for cam in cameras]) - uv  # (C, N, 2)
    sq = np.nansum(res**2, axis=2)
    seen = np.all(np.isfinite(uv), axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        err = np.sqrt(np.sum(np.where(seen, sq, 0.0), axis=0) / np.sum(seen, axis=0))
    return err[0] if single else err


def triangulate(
    cameras: Sequence[PinholeCamera], pixels, iterations: int = 10, return_error: bool = False
):
    """Triangulate: DLT, then Levenberg-Marquardt on the pixel reprojection error.

    Parameters
    ----------
    cameras : sequence of PinholeCamera, length C >= 2
    pixels : array, shape (C, N, 2) or (C, 2); NaN marks a missing view.
    iterations : int
        Refinement iterations (each one Gauss-Newton step with adaptive damping).
    return_error : bool
        Also return the RMS reprojection error per point, pixels.

    Returns
    -------
    points : array, shape (N, 3) or (3,), metres (NaN where fewer than two views).
    error : array, shape (N,) or scalar, only with ``return_error``.
    """
    uv, single = _check(cameras, pixels)
    X = np.atleast_2d(triangulate_dlt(cameras, uv))
    seen = np.all(np.isfinite(uv), axis=2)  # (C, N)
    ok = np.all(np.isfinite(X), axis=1)
    lam = np.full(X.shape[0], 1e-3)

    def residuals(P):
        res = np.stack([cam.project(P) for cam in cameras]) - uv  # (C, N, 2)
        return np.where(seen[..., None], res, 0.0)

    res = residuals(X)
    cost = np.sum(res**2, axis=(0, 2))
    for _ in range(iterations):
        J = np.zeros((len(cameras), X.shape[0], 2, 3))
        for c, cam in enumerate(cameras):
            pc = X @ cam.R.T + cam.t
            x, y, z = pc[:, 0], pc[:, 1], pc[:, 2]
            d_norm = np.zeros((X.shape[0], 2, 3))  # d(x/z, y/z)/d(pc)
            d_norm[:, 0, 0] = 1.0 / z
            d_norm[:, 0, 2] = -x / z**2
            d_norm[:, 1, 1] = 1.0 / z
            d_norm[:, 1, 2] = -y / z**2
            J[c] = np.einsum("ij,njk,kl->nil", cam.K[:2, :2], d_norm, cam.R)
        J = np.where(seen[..., None, None], J, 0.0)
        JtJ = np.einsum("cnik,cnil->nkl", J, J)
        Jtr = np.einsum("cnik,cni->nk", J, res)
        A = JtJ + lam[:, None, None] * (
            np.eye(3) * np.diagonal(JtJ, axis1=1, axis2=2)[:, None] + 1e-12 * np.eye(3)
        )
        A[~ok] = np.eye(3)
        Jtr[~ok] = 0.0
        step = -np.linalg.solve(A, Jtr[..., None])[..., 0]
        Xn = X + step
        res_n = residuals(Xn)
        cost_n = np.sum(res_n**2, axis=(0, 2))
        better = (cost_n < cost) & ok
        X = np.where(better[:, None], Xn, X)
        res = np.where(better[None, :, None], res_n, res)
        cost = np.where(better, cost_n, cost)
        lam = np.where(better, lam * 0.3, lam * 10.0)
    X[~ok] = np.nan
    out = X[0] if single else X
    if return_error:
        return out, reprojection_error(cameras, X, uv) if not single else float(
            reprojection_error(cameras, X, uv)[0]
        )
    return out


def _n_views(uv: np.ndarray) -> np.ndarray:
    return np.sum(np.all(np.isfinite(uv), axis=2), axis=0)


def _check(cameras, pixels) -> tuple[np.ndarray, bool]:
    if len(cameras) < 2:
        raise ValueError(f"triangulation needs at least two cameras, got {len(cameras)}")
    uv = np.asarray(pixels, dtype=np.float64)
    single = uv.ndim == 2
    if single:
        uv = uv[:, None, :]
    if uv.ndim != 3 or uv.shape[0] != len(cameras) or uv.shape[2] != 2:
        raise ValueError(
            f"pixels must have shape (C={len(cameras)}, N, 2) or (C, 2), got {np.shape(pixels)}"
        )
    return uv, single
