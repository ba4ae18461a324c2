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

1. **proposals** (:func:`~taskverify.extraction.hough.hough_proposals`): each pairing of
   a model edge point with an image edge point fixes the rotation (up to pi, edges being
   undirected) and, for each scale, the translation; the pairings vote in an
   ``(x, y, alpha, scale)`` accumulator;
2. **scoring** (:func:`~taskverify.extraction.scoring.score_poses`): the kernel
   correlation of the transformed model with the image's feature densities, relative to
   the model's self-match (truncated per point, so partial occlusion costs only the
   occluded share);
3. **refinement** (:func:`~taskverify.extraction.annealing.anneal`): annealed importance
   resampling of particles around the proposals, from the coarse to the fine kernel,
   ending in a mean-shift step;
4. **result** (:class:`PoseEstimate`): the best pose, the other modes (the symmetric poses
   of a symmetric part), the normalised score and the covariance of the annealed
   posterior ``p(pose) ~ exp(beta * score)``.

This module holds the search (:func:`estimate_pose`), its settings and its result; the
steps live in :mod:`~taskverify.extraction.hough` (proposals),
:mod:`~taskverify.extraction.scoring` (pose geometry and the score) and
:mod:`~taskverify.extraction.annealing` (refinement and the posterior).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from taskverify.extraction.annealing import anneal, perturb, posterior_covariance
from taskverify.extraction.features import ImageFeatures
from taskverify.extraction.hough import hough_proposals, suppress_poses
from taskverify.extraction.model import AppearanceModel
from taskverify.extraction.scoring import background_score, score_poses
from taskverify.geometry.angles import angular_distance, wrap_angle, wrap_to_symmetry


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
        :func:`~taskverify.extraction.scoring.background_score`), else it is flagged lost.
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
        :func:`~taskverify.extraction.scoring.background_score`): how well clutter alone matches.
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
    seeds = suppress_poses(props[order], params.seeds, 6.0, 0.25, 0.1)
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
