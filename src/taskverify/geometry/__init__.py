"""Pure-NumPy geometry: pinhole cameras, triangulation, angle conventions."""

from taskverify.geometry.angles import (
    angular_difference,
    angular_distance,
    circular_mean,
    symmetry_period,
    wrap_angle,
    wrap_to_symmetry,
)
from taskverify.geometry.boxes import mask_box
from taskverify.geometry.camera import PinholeCamera
from taskverify.geometry.triangulate import reprojection_error, triangulate, triangulate_dlt

__all__ = [
    "PinholeCamera",
    "angular_difference",
    "angular_distance",
    "circular_mean",
    "mask_box",
    "reprojection_error",
    "symmetry_period",
    "triangulate",
    "triangulate_dlt",
    "wrap_angle",
    "wrap_to_symmetry",
]
