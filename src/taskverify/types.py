"""Shared value types and the conventions every stage follows (docs/design.md §5).

Conventions, stated once:

* Images are ``H x W x 3`` ``uint8`` RGB arrays. Pixel coordinates: ``x`` to the right,
  ``y`` down, integer coordinates at pixel *centres* (the centre of the top-left pixel is
  ``(0, 0)``; its outer corner is ``(-0.5, -0.5)``).
* Boxes are ``xyxy`` in pixels: ``(x_min, y_min, x_max, y_max)`` with ``x_min <= x_max``.
* Angles are radians. ``theta`` is the in-plane angle of the object's principal axis in the
  image, measured from +x toward +y (clockwise on screen, since y points down), wrapped to
  the object's symmetry period ``2*pi/order`` into ``[-period/2, period/2)``. Angular
  errors are symmetry-aware (see :func:`taskverify.geometry.angles.angular_distance`).
* 3-D positions are metres in the world frame with z up. Quaternions are ``(x, y, z, w)``
  as in PyBullet and SciPy.
* Camera frames follow OpenCV: x right, y down, z forward (the optical axis).

The validators raise :class:`taskverify.errors.InputError` (a ``ValueError``) showing the
offending shape or value.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from taskverify.errors import InputError

IMAGE_WIDTH = 400
IMAGE_HEIGHT = 320


class Role(enum.StrEnum):
    """What a detector class is to its task (a task spec's ``[classes]``): the part that is
    moved, the part it goes to, or the finished task seen as one."""

    OBJECT = "object"
    TARGET = "target"
    SUCCESS = "success"


# --------------------------------------------------------------------------- validators
def check_image(image: Any, name: str = "image", size: tuple[int, int] | None = None) -> np.ndarray:
    """Return ``image`` if it is an ``H x W x 3`` uint8 RGB array, else raise.

    Parameters
    ----------
    image : array
        Candidate image.
    name : str
        Used in the error message (a file name or a camera name).
    size : (width, height), optional
        Required size.
    """
    if not isinstance(image, np.ndarray):
        raise InputError(name, f"expected an H x W x 3 uint8 array, got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise InputError(name, f"expected shape (H, W, 3), got {image.shape}")
    if image.dtype != np.uint8:
        raise InputError(name, f"expected dtype uint8, got {image.dtype}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise InputError(name, f"image is empty, shape {image.shape}")
    if size is not None and (image.shape[1], image.shape[0]) != tuple(size):
        raise InputError(
            name,
            f"expected {size[0]} x {size[1]} (W x H), got {image.shape[1]} x {image.shape[0]}",
        )
    return image


def check_finite(value: Any, name: str, shape: tuple[int | None, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a float64 array if finite (and of ``shape``; None = any length)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(None, f"expected numbers, got {value!r}", field=name) from exc
    if shape is not None:
        ok = arr.ndim == len(shape) and all(
            s is None or s == a for s, a in zip(shape, arr.shape, strict=True)
        )
        if not ok:
            want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
            raise InputError(None, f"expected shape {want}, got {arr.shape}", field=name)
    if not np.all(np.isfinite(arr)):
        raise InputError(None, f"contains NaN or inf: {arr.tolist()}", field=name)
    return arr


def check_box(box: Any, name: str = "box") -> np.ndarray:
    """Return ``box`` as a float64 ``(4,)`` xyxy array with ``x0 <= x1`` and ``y0 <= y1``."""
    arr = check_finite(box, name, (4,))
    if arr[0] > arr[2] or arr[1] > arr[3]:
        raise InputError(
            None, f"box must be xyxy with x0 <= x1 and y0 <= y1, got {arr.tolist()}", field=name
        )
    return arr


def check_quaternion(q: Any, name: str = "quaternion", tol: float = 1e-3) -> np.ndarray:
    """Return ``q`` as a unit ``(x, y, z, w)`` quaternion (renormalised), or raise."""
    arr = check_finite(q, name, (4,))
    norm = float(np.linalg.norm(arr))
    if abs(norm - 1.0) > tol:
        raise InputError(
            None, f"quaternion (x, y, z, w) must have unit norm, got norm {norm:.6g}", field=name
        )
    return arr / norm


def check_probability(p: Any, name: str) -> float:
    """Return ``p`` as a float in [0, 1], or raise."""
    if type(p) is float and 0.0 <= p <= 1.0:  # the common case, without an array's round trip
        return p
    v = float(check_finite(p, name, ()))
    if not 0.0 <= v <= 1.0:
        raise InputError(None, f"must be in [0, 1], got {v}", field=name)
    return v


# --------------------------------------------------------------------------- poses
@dataclass(frozen=True)
class Pose2D:
    """Image-plane pose: centre ``(x, y)`` in pixels and in-plane angle ``theta`` in radians."""

    x: float
    y: float
    theta: float

    def __post_init__(self) -> None:
        check_finite([self.x, self.y, self.theta], "Pose2D(x, y, theta)", (3,))

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])

    def to_dict(self) -> dict[str, float]:
        return {"x": float(self.x), "y": float(self.y), "theta": float(self.theta)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Pose2D:
        return cls(float(d["x"]), float(d["y"]), float(d["theta"]))


@dataclass(frozen=True)
class Pose3D:
    """Rigid pose in the world: ``position`` (3,) metres, ``quaternion`` (4,) as (x, y, z, w)."""

    position: np.ndarray
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", check_finite(self.position, "position", (3,)))
        object.__setattr__(self, "quaternion", check_quaternion(self.quaternion))
        self.position.setflags(write=False)
        self.quaternion.setflags(write=False)

    def matrix(self) -> np.ndarray:
        """Homogeneous transform, shape (4, 4), mapping this frame's points to the world."""
        from scipy.spatial.transform import Rotation

        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(self.quaternion).as_matrix()
        m[:3, 3] = self.position
        return m

    def yaw(self) -> float:
        """Rotation about world z (radians), from the 'ZYX' Euler decomposition."""
        from scipy.spatial.transform import Rotation

        return float(Rotation.from_quat(self.quaternion).as_euler("ZYX")[0])

    def to_dict(self) -> dict[str, list[float]]:
        return {"position": self.position.tolist(), "quaternion": self.quaternion.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Pose3D:
        return cls(np.asarray(d["position"], float), np.asarray(d["quaternion"], float))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Pose3D):
            return NotImplemented
        return bool(
            np.array_equal(self.position, other.position)
            and np.array_equal(self.quaternion, other.quaternion)
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Detection:
    """One detector output in one image.

    ``label`` is the class's :class:`Role` in ``task`` (a string of one is taken and stored
    as the Role); ``box`` is xyxy in pixels; ``score`` in [0, 1]; ``pose`` the regressed
    image-plane pose if any.
    """

    task: str
    label: Role
    box: np.ndarray
    score: float
    pose: Pose2D | None = None

    def __post_init__(self) -> None:
        try:
            role = Role(self.label)
        except ValueError:
            raise InputError(
                None,
                f"label must be one of {tuple(r.value for r in Role)}, got {self.label!r}",
                field="Detection.label",
            ) from None
        object.__setattr__(self, "label", role)
        object.__setattr__(self, "box", check_box(self.box, "Detection.box"))
        object.__setattr__(self, "score", check_probability(self.score, "Detection.score"))

    @property
    def center(self) -> np.ndarray:
        b = self.box
        return np.array([(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0])

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "task": self.task,
            "label": self.label.value,
            "box": [float(v) for v in self.box],
            "score": float(self.score),
        }
        if self.pose is not None:
            d["pose"] = self.pose.to_dict()
        return d


class Status(enum.StrEnum):
    """Task status. The estimator gives the first three; the guidance loop adds FAILURE."""

    SUCCESS = "success"
    IN_PROGRESS = "in_progress"
    UNKNOWN = "unknown"
    FAILURE = "failure"


@dataclass(frozen=True)
class TaskStatus:
    """What the estimator says about one scene (docs/design.md §3.3).

    Attributes
    ----------
    status : Status
    confidence : float
        In [0, 1]: the success score when ``status`` is success, else the detection
        confidence of the object/target pair (0 when unknown).
    task : str
    object_pose, target_pose : dict camera name -> Pose2D
        Poses per camera where the part was detected.
    relative_position : array (3,) or None
        Object minus target in the world frame, metres, when two cameras see both.
    phase : float or None
        Where on the task trajectory the object is, k in [0, 1].
    detections : dict camera name -> list of Detection
    object_position, target_position : array (3,) or None
        Each part's centre in the world frame, metres, triangulated where two cameras see
        it (the target alone too: a controller that knows where it holds the object needs
        only the target). Absolute positions carry the cameras' calibration error, which
        ``relative_position`` largely cancels.
    success_probability : float or None
        In [0, 1]: how likely the task is done, as the success judgment scored it (the
        verifier's calibrated probability, or the paper's success-class score), whatever
        the status; None where nothing was judged (no target seen).
    """

    status: Status
    confidence: float
    task: str
    object_pose: dict[str, Pose2D] = field(default_factory=dict)
    target_pose: dict[str, Pose2D] = field(default_factory=dict)
    relative_position: np.ndarray | None = None
    phase: float | None = None
    detections: dict[str, list[Detection]] = field(default_factory=dict)
    object_position: np.ndarray | None = None
    target_position: np.ndarray | None = None
    success_probability: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", Status(self.status))
        object.__setattr__(
            self, "confidence", check_probability(self.confidence, "TaskStatus.confidence")
        )
        for name in ("relative_position", "object_position", "target_position"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, check_finite(value, f"TaskStatus.{name}", (3,)))
        if self.phase is not None:
            object.__setattr__(self, "phase", check_probability(self.phase, "TaskStatus.phase"))
        if self.success_probability is not None:
            p = check_probability(self.success_probability, "TaskStatus.success_probability")
            object.__setattr__(self, "success_probability", p)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (what ``taskverify assess`` prints)."""
        return {
            "status": str(self.status),
            "confidence": float(self.confidence),
            "task": self.task,
            "object_pose": {c: p.to_dict() for c, p in self.object_pose.items()},
            "target_pose": {c: p.to_dict() for c, p in self.target_pose.items()},
            "relative_position": _vector(self.relative_position),
            "phase": None if self.phase is None else float(self.phase),
            "detections": {c: [d.to_dict() for d in ds] for c, ds in self.detections.items()},
            "object_position": _vector(self.object_position),
            "target_position": _vector(self.target_position),
            "success_probability": (
                None if self.success_probability is None else float(self.success_probability)
            ),
        }


def _vector(v) -> list[float] | None:
    return None if v is None else [float(x) for x in v]


def is_finite_number(v: Any) -> bool:
    """True for a real, finite int or float (bool excluded; an int too large for a float is
    not finite)."""
    if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.integer | np.floating):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False
