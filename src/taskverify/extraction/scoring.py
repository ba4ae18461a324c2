"""Where a pose puts the appearance model in the image, and how well it matches there.

A pose is ``(x, y, alpha, scale, u, v)`` (see :mod:`taskverify.extraction.pose`). The
model's points, stored in the part's axis frame, are deformed by ``(u, v)``, rotated by
``theta0 + alpha``, scaled and moved to ``(x, y)``; their normals follow by the inverse
transpose of the deformation. The score is the kernel correlation of the moved model
with the image's feature densities, relative to the model's self-match.
"""

from __future__ import annotations

import math

import numpy as np

from taskverify.extraction.features import (
    ImageFeatures,
    sample_bilinear,
    sample_binned,
    sample_edges,
)
from taskverify.extraction.model import AppearanceModel

TWO_PI = 2.0 * math.pi

POSE_DIM = 6  # x, y, alpha, scale, u, v


def identity_pose(model: AppearanceModel) -> np.ndarray:
    """The model view's own pose: centre at the labelled centre, no rotation, scale 1."""
    return np.array([model.center[0], model.center[1], 0.0, 1.0, 0.0, 0.0])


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
