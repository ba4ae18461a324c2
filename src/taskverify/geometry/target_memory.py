"""The memory of a resting target's image position, per camera, over a trial."""

from __future__ import annotations

import numpy as np

from taskverify.types import Pose2D


class TargetMemory:
    """Where each camera has seen a target that rests: its image points and their median.

    The target does not move while the arm does, so every sighting of it in a trial is a
    measurement of one point: the per-camera median of them places it also in a frame where
    the arm hides it, and a few false sightings do not move it. The estimator remembers its
    regressed target poses so (``static_target``), the guidance loop the centres of the
    detector's target boxes (``target_point = "box"``); each forgets with :meth:`reset` when
    a new trial begins.
    """

    def __init__(self) -> None:
        self._points: dict[str, list[np.ndarray]] = {}
        self._angles: dict[str, float] = {}

    def reset(self) -> None:
        """Forget every sighting: a new scene."""
        self._points = {}
        self._angles = {}

    def add(self, camera: str, xy, theta: float = 0.0) -> None:
        """One sighting in ``camera``: the image point ``xy`` (2,) pixels and the in-plane
        angle ``theta`` (radians; the last one seen is kept)."""
        self._points.setdefault(camera, []).append(np.array(xy, dtype=float).reshape(2))
        self._angles[camera] = float(theta)

    def __contains__(self, camera: object) -> bool:
        return camera in self._points

    @property
    def cameras(self) -> list[str]:
        """The cameras that have seen the target, in the order they first did."""
        return list(self._points)

    def position(self, camera: str) -> np.ndarray:
        """The median (2,) pixels of ``camera``'s sightings (KeyError if it has none)."""
        return np.median(self._points[camera], axis=0)

    def poses(self) -> dict[str, Pose2D]:
        """Camera -> the median image point with the last angle seen."""
        out = {}
        for camera in self._points:
            x, y = self.position(camera)
            out[camera] = Pose2D(float(x), float(y), self._angles[camera])
        return out
