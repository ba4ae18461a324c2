"""Trajectory extraction: appearance models from one view, probabilistic 2-D pose
estimation and tracking (PAPE, paper II-A), triangulated 3-D trajectories.
"""

from taskverify.extraction.features import FeatureParams, ImageFeatures, compute_features
from taskverify.extraction.model import (
    AppearanceModel,
    ModelParams,
    learn_model,
    mask_from_box,
    principal_axis,
)
from taskverify.extraction.pose import (
    Mode,
    PoseEstimate,
    SearchParams,
    estimate_pose,
    hough_proposals,
    score_poses,
)

__all__ = [
    "AppearanceModel",
    "FeatureParams",
    "ImageFeatures",
    "Mode",
    "ModelParams",
    "PoseEstimate",
    "SearchParams",
    "compute_features",
    "estimate_pose",
    "hough_proposals",
    "learn_model",
    "mask_from_box",
    "principal_axis",
    "score_poses",
]
