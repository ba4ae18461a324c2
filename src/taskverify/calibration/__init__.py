"""Camera calibration from checkerboard views.

:mod:`~taskverify.calibration.board` finds a board's corners in one order for every camera,
:mod:`~taskverify.calibration.solve` calibrates intrinsics, distortion and the cameras'
poses in one world frame (what ``taskverify calibrate`` writes into ``cameras.json``);
:mod:`taskverify.dataset.undistort` turns raw frames into the pinhole images the pipeline
reads. See docs/own-cameras.md.
"""

from taskverify.calibration.board import Board, find_corners
from taskverify.calibration.solve import CameraCalibration, calibrate_cameras

__all__ = ["Board", "CameraCalibration", "calibrate_cameras", "find_corners"]
