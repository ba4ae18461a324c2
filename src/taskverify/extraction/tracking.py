"""Tracking a part through an episode: a particle filter over image-plane poses.

Each frame the particles are **diffused** (constant-velocity prediction plus Gaussian
motion noise), part of them is **re-seeded** from fresh Hough proposals near the
prediction, so the filter recovers from a wrong turn without a restart, then all are
**re-weighted** by the kernel-correlation score (with the motion model as a prior) and
refined by the annealing schedule of :func:`taskverify.extraction.annealing.anneal`. A frame
whose best score falls below ``lost_score`` (or, where the motion model expected the part,
below ``continue_factor * lost_score``) is flagged ``lost``: its pose is not trusted, and
from the next frame on the whole image is searched
(:func:`taskverify.extraction.pose.estimate_pose`) until the part is found again, where
the filter restarts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from taskverify.extraction.annealing import (
    MotionPrior,
    anneal,
    perturb,
    shape_penalty,
    systematic_resample,
)
from taskverify.extraction.features import ImageFeatures
from taskverify.extraction.hough import hough_proposals
from taskverify.extraction.model import AppearanceModel
from taskverify.extraction.pose import PoseEstimate, SearchParams, estimate_pose, make_estimate
from taskverify.extraction.scoring import identity_pose, score_poses


@dataclass(frozen=True)
class TrackParams:
    """Particle-filter settings (taken from :class:`ExtractConfig`).

    Attributes
    ----------
    reseed_fraction : float
        Share of the particles replaced by fresh proposals each frame.
    lost_score : float
        Normalised score below which a frame is flagged lost.
    motion : (float, float, float, float, float)
        Diffusion per frame of ``(x and y px, alpha rad, log scale, u, v)``.
    velocity_damping : float
        The predicted image velocity is the last displacement times this factor.
    search_radius_px : float
        Re-seeding proposals are voted for within this distance of the prediction, plus
        the predicted displacement (a fast part's prediction is less sure).
    search_angle_rad : float
        ... and within this rotation of the predicted rotation.
    search_log_scale : float
        ... and at the predicted scale times ``exp(-this, 0, +this)``.
    prior_weight : float
        Weight of the motion prior (:class:`~taskverify.extraction.annealing.MotionPrior`,
        with ``motion`` as its standard deviations): the score a pose one standard
        deviation from the prediction gives up.
    continue_factor : float
        While the part is tracked, a pose within three standard deviations of the
        prediction is lost only below ``continue_factor * lost_score``.
    drop_ratio : float
        A score below this fraction of the last frame's triggers a search of the whole
        image (the part may have moved out of the window); its find is kept when it
        scores clearly higher.
    """

    reseed_fraction: float = 0.2
    lost_score: float = 0.3
    motion: tuple[float, float, float, float, float] = (3.0, 0.04, 0.015, 0.02, 0.02)
    velocity_damping: float = 0.8
    search_radius_px: float = 32.0
    search_angle_rad: float = 0.4
    search_log_scale: float = 0.1
    prior_weight: float = 0.005
    continue_factor: float = 0.5
    drop_ratio: float = 0.6


class PoseTracker:
    """Particle filter for one part in one camera's frames.

    Parameters
    ----------
    model : AppearanceModel
    search : SearchParams
    track : TrackParams
    rng : numpy Generator
    initial : array (6,), optional
        Starting pose (see :mod:`taskverify.extraction.pose`); default the model view's
        own pose (the model centre, no rotation, scale 1, no deformation), right for the
        model view's episode.
    """

    def __init__(
        self,
        model: AppearanceModel,
        search: SearchParams,
        track: TrackParams,
        rng: np.random.Generator,
        initial=None,
    ):
        self.model = model
        self.search = search
        self.track = track
        self.rng = rng
        start = identity_pose(model) if initial is None else np.asarray(initial, float).copy()
        self.pose = start
        self.velocity = np.zeros(2)
        self.lost = False
        self.last_score = 0.0
        self.particles = perturb(
            np.repeat(start[None], search.particles, axis=0), track.motion, rng
        )
        self.particles[0] = start

    def update(self, feats: ImageFeatures) -> PoseEstimate:
        """Track into the next frame.

        Parameters
        ----------
        feats : ImageFeatures
            The next frame's features.

        Returns
        -------
        PoseEstimate
            ``lost`` set when the score does not clear the threshold (see the module
            docstring); while lost, the whole image is searched instead.
        """
        if self.lost:
            return self._redetect(feats)
        return self._step(feats)

    def _step(self, feats: ImageFeatures) -> PoseEstimate:
        """One frame of the filter around the last pose."""
        n = self.search.particles
        rng = self.rng
        pred = self.pose.copy()
        pred[:2] += self.velocity
        moved = self.particles.copy()
        moved[:, :2] += self.velocity
        moved = perturb(moved, self.track.motion, rng)
        moved[0] = pred
        k = round(self.track.reseed_fraction * n)
        ls = self.track.search_log_scale
        fresh = hough_proposals(
            self.model,
            feats,
            self.search,
            rng,
            n=k,
            center=pred[:2],
            radius=self.track.search_radius_px + float(np.hypot(*self.velocity)),
            scales=tuple(pred[3] * np.exp([-ls, 0.0, ls])),
            alpha_range=(pred[2], self.track.search_angle_rad),
            shape=(pred[4], pred[5]),
        )
        P = np.concatenate([moved[: n - len(fresh)], fresh]) if len(fresh) else moved
        prior = MotionPrior(pred, self.track.motion, self.track.prior_weight)
        # the diffusion is the first, coarse stage of the annealing: go on from the second
        S = score_poses(self.model, feats, P) - prior.penalty(P) - shape_penalty(P, self.search)
        best, P, S, s = anneal(
            self.model, feats, P, self.search, rng, first_scored=S, prior=prior, start=1
        )
        # a weak match where the motion model expects the part (a part mostly hidden, as
        # a peg in its hole) is evidence; the same match anywhere else is not
        expected = not self.lost and float(prior.penalty(best[None])[0]) <= (
            9.0 * self.track.prior_weight
        )
        threshold = self.track.lost_score * (self.track.continue_factor if expected else 1.0)
        est = make_estimate(self.model, best, s, P, S, self.search, threshold, feats=feats, rng=rng)
        w = np.exp(self.search.posterior_beta * 0.25 * (S - S.max()))
        self.particles = P[systematic_resample(w, n, rng)]
        if est.score < self.track.drop_ratio * self.last_score:
            # a sharp drop: the part may have moved farther than the window; look everywhere
            found = estimate_pose(self.model, feats, self.search, rng, self.track.lost_score)
            if not found.lost and found.score > est.score + self.search.min_contrast:
                self._restart(found.pose)
                self.last_score = found.score
                return found
        if est.lost:
            self.lost = True
            self.velocity[:] = 0.0
        else:
            step = est.pose[:2] - self.pose[:2]
            self.velocity = self.track.velocity_damping * step if not self.lost else 0 * step
            self.pose = est.pose.copy()
            self.lost = False
            self.last_score = est.score
        return est

    def _restart(self, pose: np.ndarray) -> None:
        self.pose = pose.copy()
        self.velocity[:] = 0.0
        self.lost = False
        self.particles = perturb(
            np.repeat(pose[None], self.search.particles, axis=0), self.track.motion, self.rng
        )
        self.particles[0] = pose

    def _redetect(self, feats: ImageFeatures) -> PoseEstimate:
        """While lost: search the whole image; restart the filter where the part is found."""
        est = estimate_pose(self.model, feats, self.search, self.rng, self.track.lost_score)
        if not est.lost:
            self._restart(est.pose)
            self.last_score = est.score
        return est


def track_sequence(
    model: AppearanceModel,
    frames,
    search: SearchParams,
    track: TrackParams,
    rng: np.random.Generator,
    initial=None,
) -> list[PoseEstimate]:
    """Track a part through a sequence of frames with a fresh :class:`PoseTracker`.

    Parameters
    ----------
    model : AppearanceModel
    frames : iterable of ImageFeatures
        The frames' features, in order (the first is usually the model view's).
    search, track : SearchParams, TrackParams
    rng : numpy Generator
    initial : array (6,), optional
        Starting pose (default: the model view's own).

    Returns
    -------
    list of PoseEstimate
        One per frame (``lost`` set where the part was not found).
    """
    tracker = PoseTracker(model, search, track, rng, initial)
    return [tracker.update(f) for f in frames]
