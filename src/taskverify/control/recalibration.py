"""A bumped camera, found and corrected from its view of the static scene or with the held
object as the calibration target.

First choice, :meth:`CameraCheck.register`: the loop's first view of each camera is matched
against views the camera took with its calibration (the demonstrations' first frames): the
table, its cloth and the stands have not moved, so SIFT features matched between the two
views give the camera's turn (:func:`view_turn`), whatever the estimator makes of the held
object (its accuracy: ``docs/results.md``). A camera whose view does not match (the scene
changed: another cloth, other clutter) falls back to the held object, as follows. A camera
that moved (not only turned) is not modelled by either: parallax leaves no single turn that
the matches agree on.

With ``object_source = "robot"`` the controller places the target by triangulation with the
cameras' calibration, so a camera knocked off its calibrated pose (the ``camera`` condition:
2-4 degrees about its optical centre) moves the target by centimetres. The arm knows where
the object it holds is (:meth:`Robot.end_effector_pose` and the grasp), and the estimator
says where each camera sees it: pairs of a world point and a pixel, collected along the
approach, are a calibration target the robot carries for free.

A rotation about the optical centre maps the calibrated camera's ray to each point onto the
ray through the pixel where it is seen: ``d_i = dR v_i``. The least-squares ``dR`` over unit
rays is Wahba's problem, solved in closed form by
:meth:`scipy.spatial.transform.Rotation.align_vectors`, over the pairs that agree with the
best of candidates fitted to two pairs each (a consensus, so that false detections of the
object in clutter do not turn it). A camera is taken as bumped only when ``dR`` moves the
points it was fitted to by more than ``gate_px`` (median): the estimator's own bias on the
held object, several pixels, also turns ``dR``, and correcting a camera that did not move
would add that bias to the target. The gate is in pixels, not degrees, because the turn
about the optical axis is the least constrained by rays in a narrow cone and moves points
near the middle of the image, where the target is, the least. Turns over 10 degrees are not
believed. Why no library: OpenCV's ``solvePnP`` fits a full pose (six unknowns) and needs
the 2-D points of a rigid model; here the centre is fixed and only the rotation is unknown.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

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
    return consensus_rotation(v, d, float(inlier_px) / float(cam.K[0, 0]), max_hypotheses)


def consensus_rotation(
    v: np.ndarray, d: np.ndarray, tol: float, max_hypotheses: int = 300
) -> tuple[Rotation | None, np.ndarray]:
    """The rotation ``dR`` with ``d_i = dR v_i`` for the most pairs of unit rays (N, 3),
    within ``tol`` radians, fitted again to those; and which pairs agree (see
    :func:`rotation_offset`). None, all False, when fewer than two agree."""
    n = len(v)
    if n * (n - 1) // 2 <= max_hypotheses:
        pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    else:  # drawn with a fixed seed (pairs with a == b are skipped)
        draw = np.random.default_rng(0).integers(0, n, size=(max_hypotheses, 2))
        pairs = [(int(a), int(b)) for a, b in draw if a != b]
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


@dataclass(frozen=True)
class ViewFeatures:
    """SIFT features of one view (OpenCV): pixel positions (N, 2) and descriptors (N, 128).
    Computed once for a reference view that many trials register against."""

    points: np.ndarray
    descriptors: np.ndarray | None

    @classmethod
    def of(cls, image: np.ndarray, max_features: int = 3000) -> ViewFeatures:
        """The features of ``image`` ((H, W, 3) RGB or (H, W), uint8), at most
        ``max_features``. The contrast threshold is a tenth of OpenCV's default: a table
        cloth's wood grain is faint, and the default finds too few consistent matches on
        it."""
        import cv2

        a = np.asarray(image)
        if a.ndim == 3:
            a = cv2.cvtColor(np.ascontiguousarray(a[..., :3]).astype(np.uint8), cv2.COLOR_RGB2GRAY)
        sift = cv2.SIFT_create(nfeatures=int(max_features), contrastThreshold=0.004)
        kp, desc = sift.detectAndCompute(np.ascontiguousarray(a, dtype=np.uint8), None)
        pts = np.array([k.pt for k in kp], float).reshape(-1, 2)
        return cls(pts, desc if desc is not None and len(kp) else None)

    def __len__(self) -> int:
        return len(self.points) if self.descriptors is not None else 0


def view_turn(
    cam: PinholeCamera,
    reference: np.ndarray | ViewFeatures,
    image: np.ndarray | ViewFeatures,
    inlier_px: float = 1.5,
    ratio: float = 0.75,
) -> tuple[Rotation | None, int]:
    """How far the camera has turned about its optical centre since ``reference``, a view it
    took with its calibration: ``dR`` (the camera's frame is ``dR`` times the calibrated
    one, as :func:`rotation_offset`) and the number of matched features that agree.

    The static scene (table, cloth, stand) is the calibration target: SIFT features
    (:class:`ViewFeatures`) of both views are matched (Lowe's ratio test), and a turn about
    the optical centre maps the ray through each reference pixel onto the ray through its
    match, whatever the point's depth, so :func:`consensus_rotation` fits it over rays, the
    parts that moved (arm, object, target, a hand) being outliers. A homography fitted to
    the matches (``cv2.findHomography``) would have eight unknowns where a turn has three;
    ``(None, 0)`` when fewer than two features match.

    Parameters
    ----------
    cam : PinholeCamera
        The calibration (its intrinsics turn pixels into rays).
    reference, image : (H, W, 3) uint8 or (H, W) arrays of the camera's size, or their
        :class:`ViewFeatures`
    inlier_px : float
        Agreement of a match with the turn, pixels.
    ratio : float
        Lowe's ratio test.
    """
    import cv2

    ref = reference if isinstance(reference, ViewFeatures) else ViewFeatures.of(reference)
    now = image if isinstance(image, ViewFeatures) else ViewFeatures.of(image)
    if len(ref) < 2 or len(now) < 2:
        return None, 0
    matches = cv2.BFMatcher(cv2.NORM_L2).knnMatch(ref.descriptors, now.descriptors, k=2)
    good = [m[0] for m in matches if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    if len(good) < 2:
        return None, 0
    uv_r = ref.points[[m.queryIdx for m in good]]
    uv_i = now.points[[m.trainIdx for m in good]]
    tol = float(inlier_px) / float(cam.K[0, 0])
    rot, kept = consensus_rotation(pixel_rays(cam, uv_r), pixel_rays(cam, uv_i), tol)
    return rot, int(kept.sum())


def triangulated_target(
    cameras: Mapping, corrected: Mapping, target_pose: Mapping | None
) -> np.ndarray | None:
    """The target's centre (3,) triangulated from its image poses per camera (objects with
    ``x``, ``y``), each camera's corrected calibration where it has one; None when fewer
    than two of ``cameras`` have a finite pose or the point is not finite."""
    names, uv = [], []
    for name, pose in (target_pose or {}).items():
        xy = image_xy(pose) if name in cameras else None
        if xy is not None:
            names.append(name)
            uv.append([xy])
    if len(names) < 2:
        return None
    cams = [corrected.get(n, cameras[n]) for n in names]
    pts = triangulate(cams, np.asarray(uv))
    return pts[0] if np.all(np.isfinite(pts[0])) else None


def image_xy(pose) -> np.ndarray | None:
    """An image pose's centre (2,) pixels (any object with ``x`` and ``y``), or None when
    it has none or it is not finite."""
    try:
        uv = np.array([float(pose.x), float(pose.y)])
    except (AttributeError, TypeError, ValueError):
        return None
    return uv if np.all(np.isfinite(uv)) else None


def image_shift(cam: PinholeCamera, rot: Rotation, n: int = 5) -> float:
    """Median distance, pixels, that turning ``cam`` by ``rot`` moves the points seen on an
    ``n`` x ``n`` grid over its image."""
    w, h = cam.width, cam.height
    uv = np.stack(np.meshgrid(np.linspace(0, w, n), np.linspace(0, h, n)), -1).reshape(-1, 2)
    d = rot.apply(pixel_rays(cam, uv)) @ np.asarray(cam.K, float).T
    moved = d[:, :2] / d[:, 2:3]
    return float(np.median(np.linalg.norm(moved - uv, axis=1)))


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
        to by more than this, median, pixels: above the estimator's bias on the held
        object, below what a bump of the ``camera`` condition moves them
        (``docs/guide-your-arm.md``).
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
        self.registered: dict[str, int] = {}  # camera -> agreeing features (register())
        self._by_view: dict[str, PinholeCamera] = {}  # corrections found by register()

    def register(
        self,
        images: Mapping[str, np.ndarray],
        references: Mapping[str, Sequence[np.ndarray | ViewFeatures]],
        min_matches: int = 40,
        gate_px: float = 2.0,
    ) -> None:
        """Judge each camera by its view of the static scene (:func:`view_turn`) against
        the ``references`` it took with its calibration (the best-matching one counts).

        A camera with at least ``min_matches`` agreeing features is judged by its view from
        then on, not by the held object: corrected when the turn moves the image by more
        than ``gate_px`` (median over the image, pixels), left as calibrated otherwise. The
        static scene gives hundreds of matches to a pixel, where the estimator's view of the
        held object is biased by several pixels. Cameras whose view does not match (another
        scene, a cloth changed) stay with the held object's pairs (:meth:`add`)."""
        for name, cam in self.cameras.items():
            if name in self.registered or name not in images:
                continue
            best: tuple[Rotation | None, int] = (None, 0)
            refs = references.get(name, ())
            now = ViewFeatures.of(images[name]) if len(refs) else None
            for ref in refs:
                rot, n = view_turn(cam, ref, now)
                if rot is not None and n > best[1]:
                    best = (rot, n)
            rot, n = best
            if rot is None or n < int(min_matches) or rot.magnitude() > MAX_TURN_RAD:
                continue
            self.registered[name] = n
            self.turns[name] = float(rot.magnitude())
            self.shifts[name] = image_shift(cam, rot)
            if self.shifts[name] > float(gate_px):
                self._by_view[name] = rotated(cam, rot)
        self._judge()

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
        self.corrected = dict(self._by_view)
        for name, cam in self.cameras.items():
            if name in self.registered:
                continue  # judged by its view of the scene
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
        return triangulated_target(self.cameras, self.corrected, target_pose)
