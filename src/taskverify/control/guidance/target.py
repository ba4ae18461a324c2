"""Where the target is, for ``object_source = "robot"``: from the detector's target boxes
remembered over the trial, the cameras the camera check corrected, or one camera's ray at
the height the prior implies; and the relative position the loop steers by."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import SimpleNamespace
from typing import Any

import numpy as np

from taskverify.config import GuideConfig
from taskverify.control.guidance.state import TrialState
from taskverify.control.recalibration import CameraCheck, image_xy, triangulated_target
from taskverify.types import Status, TaskStatus


def finite3(value) -> np.ndarray | None:
    """``value`` as three finite floats, else None."""
    if value is None:
        return None
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        return None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        return None
    return arr


def relative_of(
    status: TaskStatus, success_too: bool = False, held=None, target=None
) -> np.ndarray | None:
    """The status's relative position (3,) metres when it is usable, else None.

    Usable: the status is ``Status.IN_PROGRESS`` (or, with ``success_too``,
    ``Status.SUCCESS``), and it has a relative position. With ``held`` (the object's centre
    (3,) as the robot knows it from its joints) the answer is ``held - target_position``
    instead: the cameras place only the target (``object_source = "robot"``), so a
    ``Status.UNKNOWN`` status whose target position is known is usable too (the held object
    alone was not seen); one without a target position is not. ``target`` (3,), when
    given, replaces the status's target position (the controller's own triangulation with
    corrected cameras); it and ``held`` must be three finite numbers to count.
    """
    usable = (Status.IN_PROGRESS, Status.SUCCESS) if success_too else (Status.IN_PROGRESS,)
    if held is not None:  # the object's own image may be missing: the arm knows where it is
        usable += (Status.UNKNOWN,)
    if status.status not in usable:
        return None
    if held is None:
        return finite3(status.relative_position)
    target = finite3(target if target is not None else status.target_position)
    held = finite3(held)
    return None if target is None or held is None else held - target


def best_target_centre(detections) -> np.ndarray | None:
    """The centre (2,) of the highest-scoring finite ``target`` box among ``detections``
    (:class:`~taskverify.types.Detection`, or objects with its ``label``, ``score`` and
    ``box`` (x0, y0, x1, y1)); None when there is none. Malformed entries are skipped:
    :class:`~taskverify.types.TaskStatus` does not check what its ``detections`` hold."""
    best, best_score = None, -np.inf
    try:
        items = list(detections)
    except TypeError:
        return None
    for d in items:
        try:
            if d.label != "target":
                continue
            score = float(d.score)
            b = np.asarray(d.box, dtype=float).reshape(-1)
        except (AttributeError, TypeError, ValueError, OverflowError):
            continue
        if b.shape != (4,) or not np.all(np.isfinite(b)) or not np.isfinite(score):
            continue
        if score > best_score:
            best, best_score = np.array([0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3])]), score
    return best


class TargetLocator:
    """Places the resting target when the arm knows where the held object is.

    Parameters
    ----------
    cfg : GuideConfig
        Reads ``object_source``, ``target_point``, ``recalibrate_px`` and
        ``one_camera_target``.
    cameras : mapping camera name -> PinholeCamera, optional
        The calibration the robot has; without it the estimator's own target position is
        used.
    reference_views : mapping camera name -> list of images or ViewFeatures, optional
        Views the cameras took with that calibration, against which the loop's first view
        is registered (:meth:`CameraCheck.register`).
    """

    def __init__(
        self,
        cfg: GuideConfig,
        cameras: Mapping[str, Any] | None = None,
        reference_views: Mapping[str, Any] | None = None,
    ) -> None:
        self.cfg = cfg
        self.cameras = dict(cameras) if cameras else None
        self.reference_views = {k: list(v) for k, v in (reference_views or {}).items()}

    def camera_check(self) -> CameraCheck | None:
        """A new trial's camera check (:class:`~taskverify.control.recalibration.CameraCheck`):
        with cameras, ``object_source = "robot"`` and ``recalibrate_px > 0``; else None."""
        cfg = self.cfg
        use = self.cameras and cfg.object_source == "robot" and cfg.recalibrate_px > 0
        return CameraCheck(self.cameras, gate_px=cfg.recalibrate_px) if use else None

    def register(self, state: TrialState, frames: Mapping[str, np.ndarray]) -> None:
        """The trial's first view: is a camera turned from its calibration?
        (:meth:`CameraCheck.register`, once per trial, with reference views only.)"""
        if state.check is not None and self.reference_views and not state.registered:
            state.check.register(frames, self.reference_views)
            state.registered = True

    def locate(
        self,
        state: TrialState,
        status: TaskStatus,
        held: np.ndarray | None,
        early: bool,
        prior_height: Callable[[], float | None],
    ) -> np.ndarray | None:
        """The target's centre (3,) metres as the loop places it, or None to take the
        status's ``target_position``.

        The target is placed by the camera check's corrected cameras where one is corrected
        (which is fed, on the approach, the held object's centre ``held`` against its image
        poses, also those of a claim not believed: ``early``), from the detector's target
        boxes with ``target_point = "box"`` (:meth:`box_centres`), and, where one camera
        sees it, on that camera's ray at the height the prior implies
        (``one_camera_target``, :meth:`at_height`; ``prior_height`` gives it, metres).
        Without ``held`` (``object_source = "vision"``) nothing is placed.
        """
        target = None
        tpose = status.target_pose
        boxes = held is not None and self.cfg.target_point == "box" and bool(self.cameras)
        if boxes:
            tpose = self.box_centres(state, status, tpose)
        if state.check is not None and held is not None:
            # On the approach only; a claim not believed carries the object's poses too.
            if state.k < 1.0 and (early or status.status == Status.IN_PROGRESS):
                state.check.add(held, status.object_pose)
            target = state.check.target_position(tpose)  # None while no camera is corrected
        if boxes and (state.check is None or not state.check.corrected):
            target = triangulated_target(self.cameras, {}, tpose)
        if held is not None and target is None and self.cfg.one_camera_target:
            if boxes or status.target_position is None:
                target = self.at_height(state, tpose, prior_height)
        return target

    def box_centres(self, state: TrialState, status: TaskStatus, regressed=None) -> dict:
        """``target_point = "box"``: the target's image position per camera from the
        detector's best target box (its centre), remembered over the trial
        (:class:`~taskverify.geometry.target_memory.TargetMemory`, the median): the target
        rests, and the arm hides it near the end. Camera -> object with ``x``, ``y``
        (pixels). The default, as the box centres place the resting target better than the
        regressed poses (``docs/guide-your-arm.md``).

        A camera that has never had a target box keeps its ``regressed`` pose (the status's
        ``target_pose``), so an estimator without detections is steered as with
        ``"regression"``."""
        memory = state.target_boxes
        for cam, dets in status.detections.items():
            centre = best_target_centre(dets)
            if centre is not None and cam in self.cameras:
                memory.add(cam, centre)
        out = {
            cam: pose
            for cam, pose in dict(regressed or {}).items()
            if cam not in memory and image_xy(pose) is not None
        }
        for cam in memory.cameras:
            x, y = memory.position(cam)
            out[cam] = SimpleNamespace(x=float(x), y=float(y))
        return out

    def at_height(
        self, state: TrialState, target_pose, height: Callable[[], float | None]
    ) -> np.ndarray | None:
        """The target's centre (3,) from the cameras that see it when too few do to
        triangulate it: each one's ray through the target's pixel meets the height
        ``height()`` (metres; the prior's, :meth:`.goal.GoalFusion.prior_target_height`),
        and the points are averaged. None without cameras, a height or a finite image pose.
        The target rests on the table: its height is what the calibration knows best, and a
        single view then places it across the table."""
        if not self.cameras or not target_pose:
            return None
        z = height()
        if z is None:
            return None
        corrected = state.check.corrected if state.check is not None else {}
        points = []
        for name, pose in dict(target_pose).items():
            cam = corrected.get(name) or self.cameras.get(name)
            uv = image_xy(pose)
            if cam is None or uv is None:
                continue
            p = cam.point_at_height(uv[None], z)[0]
            if np.all(np.isfinite(p)):
                points.append(p)
        return np.mean(points, axis=0) if points else None
