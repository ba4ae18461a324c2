"""The extraction's settings (:class:`~taskverify.config.ExtractConfig`) as the parameters
of feature extraction, the appearance model, pose search and tracking."""

from __future__ import annotations

from taskverify.config import ExtractConfig
from taskverify.extraction.features import FeatureParams
from taskverify.extraction.model import ModelParams
from taskverify.extraction.pose import SearchParams
from taskverify.extraction.tracking import TrackParams


def feature_params(cfg: ExtractConfig) -> FeatureParams:
    """The Canny thresholds of the edge features."""
    return FeatureParams(canny_low=cfg.canny_low, canny_high=cfg.canny_high)


def model_params(cfg: ExtractConfig) -> ModelParams:
    """How many edge, gradient and colour points an appearance model keeps."""
    return ModelParams(
        edge_points=cfg.edge_points,
        gradient_points=cfg.gradient_points,
        color_points=cfg.color_points,
        min_edge_points=cfg.min_edge_points,
    )


def search_params(cfg: ExtractConfig) -> SearchParams:
    """Particles, Hough proposals and scales of the pose search."""
    return SearchParams(particles=cfg.particles, proposals=cfg.proposals, scales=cfg.scales)


def track_params(cfg: ExtractConfig, role: str) -> TrackParams:
    """Tracker settings; the target, still during a demonstration, diffuses less."""
    m = cfg.motion_px if role == "object" else cfg.target_motion_px
    return TrackParams(
        reseed_fraction=cfg.reseed_fraction,
        lost_score=cfg.lost_score,
        motion=(m, 0.04 * m / 3.0, 0.015 * m / 3.0, 0.02 * m / 3.0, 0.02 * m / 3.0),
        prior_weight=cfg.prior_weight,
        search_radius_px=cfg.search_radius_px if role == "object" else 2.0 * m + 4.0,
    )
