"""A bumped camera, found and corrected with the held object as the calibration target.

With ``object_source = "robot"`` the controller places the target by triangulation with the
cameras' calibration, so a camera knocked off its calibrated pose (the ``camera`` condition:
2-4 degrees about its optical centre) moves the target by centimetres. The arm knows where
the object it holds is (:meth:`Robot.end_effector_pose` and the grasp), and the estimator
says where each camera sees it: pairs of a world point and a pixel, collected along the
approach, are a calibration target the robot carries for free.

A rotation about the optical centre maps the calibrated camera's ray to each point onto the
ray through the pixel where it is seen: ``d_i = dR v_i``. The least-squares ``dR`` over unit
rays is Wahba's problem, solved in closed form by :meth:`scipy.spatial.transform.Rotation.
align_vectors`, over the pairs that agree with the best of candidates fitted to two pairs
each (a consensus, so that false detections of the object in clutter do not turn it). A
camera is taken as bumped only when ``dR`` moves the points it was fitted to by more than
``gate_px`` (median): the estimator's own bias on the held object (in the quick model's
robot trials 5-11 px) also turns ``dR``, and correcting a camera that did not move would
add that bias to the target. The gate is in pixels, not degrees, because the turn about
the optical axis is the least constrained by rays in a narrow cone (0.5 degrees off with
1 px of noise) and moves points near the middle of the image, where the target is, the
least. Turns over 10 degrees are not believed. Why no library: OpenCV's ``solvePnP`` fits a
full pose (six unknowns) and needs the 2-D points of a rigid model; here the centre is
fixed and only the rotation is unknown.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.geometry import PinholeCamera, triangulate

MAX_TURN_RAD = np.radians(10.0)  # a larger turn is not believed (the view would be lost)


def camera_rays(cam: PinholeCamera, points: np.ndarray) -> np.ndarray:
    """Unit rays (N, 3) in the camera's frame to world ``points`` (N, 3)."""
    v = np.asarray(points, float) @ cam.R.T + cam.t
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def pixel_rays(cam: PinholeCamera, pixels: np.ndarray) -> np.ndarray:
    """Unit rays (N, 3) in the camera's frame through ``pixels`` (N, 2)."""
    uv = np.asarray(pixels, float)
    d = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(cam.K).T
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def rotation_offset(
    cam: PinholeCamera, points, pixels, inlier_px: float = 8.0, max_hypotheses: int = 300
) -> tuple[Rotation | None, np.ndarray]:
    """The rotation ``dR`` about the optical centre that best maps the calibrated camera's
    rays to ``points`` onto the rays through ``pixels``; and which pairs agree with it.

    A consensus fit: each pair of pairs gives a candidate (``max_hypotheses`` of them at
    most, drawn with a fixed seed), the one with the most pairs whose rays agree within
    ``inlier_px`` wins, and ``dR`` is fitted again to those (false detections of the held
    object, in clutter, must not turn the camera).

    Parameters
    ----------
    cam : PinholeCamera
        The calibration the robot has.
    points : array (N, 3), metres; pixels : array (N, 2); N >= 2
    inlier_px : float
        Agreement, pixels (as an angle: ``inlier_px / fx``).
    max_hypotheses : int

    Returns
    -------
    rotation : Rotation or None
        ``dR``: the camera's frame is ``dR`` times the calibrated one; None when the rays
        do not determine it (nearly parallel).
    kept : bool array (N,)
        The pairs that agree with it.
    """
    v, d = camera_rays(cam, points), pixel_rays(cam, pixels)
    n = len(v)
    tol = float(inlier_px) / float(cam.K[0, 0])
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    if len(pairs) > max_hypotheses:
        pick = np.random.default_rng(0).choice(len(pairs), max_hypotheses, replace=False)
        pairs = [pairs[k] for k in pick]
    best, best_kept = None, np.zeros(n, bool)
    for a, b in pairs or [(0, 0)]:
        rot = _align(d[[a, b]], v[[a, b]]) if a != b else _align(d, v)
        if rot is None:
            continue
        res = np.arccos(np.clip(np.sum(d * rot.apply(v), axis=1), -1.0, 1.0))
        kept = res <= tol
        if kept.sum() > best_kept.sum():
            best, best_kept = rot, kept
    if best is None or best_kept.sum() < 2:
        return None, np.zeros(n, bool)
    return _align(d[best_kept], v[best_kept]), best_kept


def _align(d: np.ndarray, v: np.ndarray) -> Rotation | None:
    """``align_vectors(d, v)``, or None where SciPy finds the rotation poorly defined (rays
    nearly parallel)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        try:
            rot, _ = Rotation.align_vectors(d, v)
        except UserWarning:
            return None
    return rot


def image_xy(pose) -> np.ndarray | None:
    """An image pose's centre (2,) pixels (any object with ``x`` and ``y``), or None when
    it has none or it is not finite."""
    try:
        uv = np.array([float(pose.x), float(pose.y)])
    except (AttributeError, TypeError, ValueError):
        return None
    return uv if np.all(np.isfinite(uv)) else None


def rotated(cam: PinholeCamera, rot: Rotation) -> PinholeCamera:
    """``cam`` turned by ``rot`` about its optical centre (same intrinsics and centre)."""
    m = rot.as_matrix()
    return cam.with_extrinsics(m @ cam.R, m @ cam.t)


class CameraCheck:
    """Collects (object centre, pixel) pairs per camera and corrects bumped cameras.

    Parameters
    ----------
    cameras : mapping camera name -> PinholeCamera
        The calibration the robot has (``cameras.json``).
    gate_px : float
        A camera is corrected only when its estimated turn moves the points it was fitted
        to by more than this, median, pixels (a 2-degree bump moves them about 18 px here).
    min_pairs : int
        Pairs a camera needs before it is judged.
    min_spread_m : float
        ... spread at least this far (the largest distance between two of its points).
    """

    def __init__(
        self,
        cameras: Mapping[str, PinholeCamera],
        gate_px: float = 15.0,
        min_pairs: int = 5,
        min_spread_m: float = 0.04,
    ):
        self.cameras = dict(cameras)
        self.gate_px = float(gate_px)
        self.min_pairs = int(min_pairs)
        self.min_spread_m = float(min_spread_m)
        self.points: dict[str, list[np.ndarray]] = {c: [] for c in self.cameras}
        self.pixels: dict[str, list[np.ndarray]] = {c: [] for c in self.cameras}
        self.turns: dict[str, float] = {}  # camera -> estimated turn, radians (judged ones)
        self.shifts: dict[str, float] = {}  # camera -> median shift of its points, pixels
        self.corrected: dict[str, PinholeCamera] = {}

    def add(self, centre, object_pose: Mapping) -> None:
        """One observation: the object's centre (3,) as the arm knows it, and the
        estimator's per-camera image poses of it (objects with ``x`` and ``y``)."""
        centre = np.asarray(centre, float).reshape(3)
        if not np.all(np.isfinite(centre)):
            return
        for name, pose in (object_pose or {}).items():
            if name not in self.cameras:
                continue
            uv = image_xy(pose)
            if uv is not None:
                self.points[name].append(centre)
                self.pixels[name].append(uv)
        self._judge()

    def _judge(self) -> None:
        self.corrected = {}
        for name, cam in self.cameras.items():
            pts = np.asarray(self.points[name])
            if len(pts) < self.min_pairs:
                continue
            spread = float(np.max(np.linalg.norm(pts[:, None] - pts[None], axis=2)))
            if spread < self.min_spread_m:
                continue
            rot, kept = rotation_offset(cam, pts, np.asarray(self.pixels[name]))
            if rot is None or kept.sum() < max(self.min_pairs, 0.5 * len(pts)):
                continue  # no turn that most of what was seen agrees with
            turned = rotated(cam, rot)
            shift = np.linalg.norm(turned.project(pts) - cam.project(pts), axis=1)
            self.turns[name] = float(rot.magnitude())
            self.shifts[name] = float(np.median(shift))
            if self.gate_px < self.shifts[name] and rot.magnitude() <= MAX_TURN_RAD:
                self.corrected[name] = turned

    def target_position(self, target_pose: Mapping) -> np.ndarray | None:
        """The target's centre (3,) triangulated with the corrected cameras from the
        estimator's per-camera image poses of it; None when no camera was corrected (use
        the estimator's own ``target_position``) or fewer than two cameras see it."""
        if not self.corrected:
            return None
        names, uv = [], []
        for name, pose in (target_pose or {}).items():
            if name not in self.cameras:
                continue
            xy = image_xy(pose)
            if xy is not None:
                names.append(name)
                uv.append([xy])
        if len(names) < 2:
            return None
        cams = [self.corrected.get(n, self.cameras[n]) for n in names]
        pts = triangulate(cams, np.asarray(uv))
        return pts[0] if np.all(np.isfinite(pts[0])) else None
