"""Undistort raw camera frames into the pinhole images the pipeline works on.

A calibrated camera (:class:`~taskverify.geometry.camera.PinholeCamera` with
``distortion``) keeps its intrinsics ``K`` for the undistorted image: OpenCV's
``initUndistortRectifyMap`` with ``K`` as the new camera matrix, so the pixel grid stays
the raw one (barrel distortion leaves a thin border without image at the edges). The maps
are built once per camera and applied with ``remap`` per frame.
"""

from __future__ import annotations

import numpy as np

from taskverify.geometry.camera import PinholeCamera


class Undistorter:
    """``undistort(frame)``: a raw (H, W, 3) uint8 frame of ``camera`` to its pinhole image.

    A camera without distortion gives the frame back unchanged.
    """

    def __init__(self, camera: PinholeCamera):
        self.camera = camera
        self._maps = None
        if camera.distortion:
            import cv2

            self._maps = cv2.initUndistortRectifyMap(
                camera.K,
                np.asarray(camera.distortion, np.float64),
                None,
                camera.K,
                camera.size,
                cv2.CV_16SC2,
            )

    def __call__(self, frame: np.ndarray) -> np.ndarray:
        if self._maps is None:
            return frame
        import cv2

        return cv2.remap(frame, *self._maps, interpolation=cv2.INTER_LINEAR)
