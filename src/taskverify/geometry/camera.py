"""Pinhole camera model (pure NumPy).

Conventions (see :mod:`taskverify.types`): the camera frame is OpenCV's (x right, y down,
z forward); ``R, t`` map world points into it, ``x_cam = R @ x_world + t``; pixel
coordinates have integer values at pixel centres. With these, :meth:`PinholeCamera.project`
agrees with ``cv2.projectPoints`` (no distortion).

The OpenGL matrices (:meth:`gl_view_matrix`, :meth:`gl_projection_matrix`) are the same
camera for renderers that take them (PyBullet's ``getCameraImage``): they map the pixel
*centre* convention above onto OpenGL's window coordinates, where pixel ``i`` spans
``[i, i + 1)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from taskverify.errors import InputError
from taskverify.types import is_finite_number


def _as_matrix(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(None, f"expected numbers of shape {shape}, got {value!r}", name) from exc
    if arr.shape != shape:
        raise InputError(None, f"expected shape {shape}, got {arr.shape}", name)
    if not np.all(np.isfinite(arr)):
        raise InputError(None, "contains NaN or inf", name)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class PinholeCamera:
    """A calibrated pinhole camera.

    Every method models the *undistorted* image: the workspace stores frames undistorted
    (``taskverify import`` undistorts them), so the rest of the pipeline never sees lens
    distortion. ``distortion`` keeps the raw camera's coefficients for the entry points
    that read raw frames (see :mod:`taskverify.dataset.undistort`).

    Attributes
    ----------
    name : str
    K : array, shape (3, 3)
        Intrinsics: ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
    R : array, shape (3, 3)
        World-to-camera rotation (orthonormal, det +1).
    t : array, shape (3,)
        World-to-camera translation, metres.
    width, height : int
        Image size in pixels.
    distortion : tuple of float
        OpenCV's distortion coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])`` of the raw
        camera, whose intrinsics are ``K`` too; empty for a camera without distortion.
    """

    name: str
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    distortion: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", _as_matrix(self.K, (3, 3), f"{self.name}.K"))
        object.__setattr__(self, "R", _as_matrix(self.R, (3, 3), f"{self.name}.R"))
        object.__setattr__(self, "t", _as_matrix(self.t, (3,), f"{self.name}.t"))
        K, R = self.K, self.R
        if (
            K[0, 0] <= 0
            or K[1, 1] <= 0
            or K[1, 0] != 0
            or K[2, 0] != 0
            or K[2, 1] != 0
            or K[2, 2] != 1
        ):
            raise InputError(
                None,
                f"K must be upper triangular with fx, fy > 0 and K[2, 2] = 1, got {K.tolist()}",
                f"{self.name}.K",
            )
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise InputError(
                None,
                f"R must be a rotation (orthonormal, det +1), got {R.tolist()}",
                f"{self.name}.R",
            )
        for attr in ("width", "height"):
            v = getattr(self, attr)
            if not is_finite_number(v) or int(v) != v or v <= 0:
                raise InputError(
                    None, f"must be a positive integer, got {v!r}", f"{self.name}.{attr}"
                )
            object.__setattr__(self, attr, int(v))
        raw = self.distortion
        raw = list(raw) if isinstance(raw, (list, tuple, np.ndarray)) else [raw]
        d = tuple(float(x) for x in _as_matrix(raw, (len(raw),), f"{self.name}.distortion"))
        if len(d) not in (0, 4, 5, 8):
            raise InputError(
                None,
                f"expected 4, 5 or 8 coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6]]), "
                f"got {len(d)}",
                f"{self.name}.distortion",
            )
        object.__setattr__(self, "distortion", d if any(d) else ())

    # ------------------------------------------------------------------ construction
    @classmethod
    def look_at(
        cls,
        name: str,
        eye,
        target,
        up=(0.0, 0.0, 1.0),
        fov_y_deg: float = 50.0,
        width: int = 400,
        height: int = 320,
    ) -> PinholeCamera:
        """Camera at ``eye`` looking at ``target``, image-up as close to ``up`` as possible.

        ``fov_y_deg`` is the vertical field of view; pixels are square and the principal
        point is the image centre, ``((W - 1) / 2, (H - 1) / 2)``. A camera looking along
        ``up`` (straight down at a table, say) has no image-up closest to it; its image-up
        is then the world axis least aligned with the view, so that such a camera is built
        the same way every time.

        Raises
        ------
        ValueError
            ``eye`` and ``target`` coincide.
        """
        eye = np.asarray(eye, float)
        forward = np.asarray(target, float) - eye
        norm = np.linalg.norm(forward)
        if not norm > 1e-9:
            raise ValueError(f"camera {name}: eye and target coincide at {eye.tolist()}")
        forward /= norm
        right = np.cross(forward, np.asarray(up, float))
        if np.linalg.norm(right) < 1e-6 * max(1.0, np.linalg.norm(up)):
            right = np.cross(forward, np.eye(3)[int(np.argmin(np.abs(forward)))])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        R = np.stack([right, down, forward])
        f = (height / 2.0) / np.tan(np.radians(fov_y_deg) / 2.0)
        K = np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0, 0, 1.0]])
        return cls(name, K, R, -R @ eye, width, height)

    def with_extrinsics(self, R, t) -> PinholeCamera:
        """The same intrinsics (and distortion) at another pose."""
        return PinholeCamera(self.name, self.K, R, t, self.width, self.height, self.distortion)

    # ------------------------------------------------------------------ properties
    @property
    def center(self) -> np.ndarray:
        """Optical centre in the world, metres, shape (3,)."""
        return -self.R.T @ self.t

    @property
    def projection_matrix(self) -> np.ndarray:
        """``P = K [R | t]``, shape (3, 4)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return self.width, self.height

    # ------------------------------------------------------------------ maps
    def to_camera(self, points) -> np.ndarray:
        """World points ``(N, 3)`` (or ``(3,)``) to camera-frame points, same shape."""
        p = np.asarray(points, float)
        return p @ self.R.T + self.t

    def project(self, points, return_depth: bool = False):
        """Project world points ``(N, 3)`` (or ``(3,)``) to pixels ``(N, 2)`` (or ``(2,)``).

        Points at or behind the camera give NaN pixels. With ``return_depth`` also returns
        the camera-frame depth ``z`` (metres) per point.
        """
        pc = self.to_camera(points)
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = pc @ self.K.T
            uv = uvw[..., :2] / uvw[..., 2:3]
        uv = np.where((z > 1e-12)[..., None], uv, np.nan)
        return (uv, z) if return_depth else uv

    def backproject(self, pixels, depth) -> np.ndarray:
        """Pixels ``(N, 2)`` at camera depths ``depth`` (metres, ``(N,)`` or scalar) to world."""
        uv = np.asarray(pixels, float)
        d = np.asarray(depth, float)
        ones = np.ones((*uv.shape[:-1], 1))
        rays = np.concatenate([uv, ones], axis=-1) @ np.linalg.inv(self.K).T  # z = 1
        pc = rays * d[..., None] if d.ndim else rays * d
        return (pc - self.t) @ self.R

    def ray_directions(self, pixels) -> np.ndarray:
        """Unit viewing-ray directions in the world for pixels ``(N, 2)``."""
        uv = np.asarray(pixels, float)
        ones = np.ones((*uv.shape[:-1], 1))
        d = (np.concatenate([uv, ones], axis=-1) @ np.linalg.inv(self.K).T) @ self.R
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def point_at_height(self, pixels, z: float) -> np.ndarray:
        """World points ``(N, 3)`` where the viewing rays through ``pixels`` ``(N, 2)`` meet
        the horizontal plane at height ``z``; NaN where a ray runs parallel to it or meets
        it behind the camera."""
        d = self.ray_directions(pixels)
        c = self.center
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (float(z) - c[2]) / d[..., 2]
        s = np.where(np.isfinite(s) & (s > 0), s, np.nan)
        return c + s[..., None] * d

    def in_image(self, pixels, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of pixels inside the image (pixel-centre convention)."""
        uv = np.asarray(pixels, float)
        lo = -0.5 + margin
        with np.errstate(invalid="ignore"):
            return (
                (uv[..., 0] >= lo)
                & (uv[..., 0] <= self.width - 0.5 - margin)
                & (uv[..., 1] >= lo)
                & (uv[..., 1] <= self.height - 0.5 - margin)
            )

    def inplane_angle(self, origin, direction) -> np.ndarray:
        """Image angle (radians, from +x toward +y) of a 3-D direction through ``origin``.

        The exact tangent of the projected line at ``origin``: the Jacobian of the
        projection applied to ``direction``. ``origin`` and ``direction`` are ``(3,)`` or
        ``(N, 3)``; the result is unwrapped, in ``(-pi, pi]``.
        """
        pc = self.to_camera(origin)
        dc = np.asarray(direction, float) @ self.R.T
        x, y, z = pc[..., 0], pc[..., 1], pc[..., 2]
        dx, dy, dz = dc[..., 0], dc[..., 1], dc[..., 2]
        K = self.K
        du_n = (dx * z - x * dz) / z**2  # derivative of normalised x
        dv_n = (dy * z - y * dz) / z**2
        du = K[0, 0] * du_n + K[0, 1] * dv_n
        dv = K[1, 1] * dv_n
        return np.arctan2(dv, du)

    # ------------------------------------------------------------------ OpenGL
    def gl_view_matrix(self) -> list[float]:
        """OpenGL view matrix (16 floats, column-major) as PyBullet's renderer takes it."""
        m = np.eye(4)
        m[:3, :3] = self.R
        m[:3, 3] = self.t
        flip = np.diag([1.0, -1.0, -1.0, 1.0])  # OpenCV camera -> OpenGL camera (looks -z)
        return (flip @ m).flatten(order="F").tolist()

    def gl_projection_matrix(
        self, near: float = 0.01, far: float = 10.0, pixel_center: float = 0.5
    ) -> list[float]:
        """OpenGL projection matrix (16 floats, column-major) matching ``K`` and the size.

        Maps pixel centre ``u`` to window coordinate ``u + pixel_center`` and flips rows so
        that row 0 of the rendered image is the top, as PyBullet returns it.
        ``pixel_center`` is where a rasteriser samples pixel ``i``: ``i + 0.5`` for OpenGL
        (PyBullet's ``ER_BULLET_HARDWARE_OPENGL``), ``i + 0.0`` for PyBullet's CPU
        ``ER_TINY_RENDERER`` (with 0.5 its images come out shifted by half a pixel, +0.5 in
        x and -0.5 in y).
        """
        K, W, H = self.K, self.width, self.height
        s = float(pixel_center)
        P = np.zeros((4, 4))
        P[0, 0] = 2.0 * K[0, 0] / W
        P[0, 1] = -2.0 * K[0, 1] / W
        P[0, 2] = 1.0 - 2.0 * (K[0, 2] + s) / W
        P[1, 1] = 2.0 * K[1, 1] / H
        P[1, 2] = 2.0 * (K[1, 2] + 1.0 - s) / H - 1.0
        P[2, 2] = -(far + near) / (far - near)
        P[2, 3] = -2.0 * far * near / (far - near)
        P[3, 2] = -1.0
        return P.flatten(order="F").tolist()

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict[str, Any]:
        """The ``cameras.json`` entry (``distortion`` only where there is one)."""
        out = {
            "K": self.K.tolist(),
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "width": self.width,
            "height": self.height,
        }
        if self.distortion:
            out["distortion"] = list(self.distortion)
        return out

    @classmethod
    def from_dict(cls, name: str, d: Mapping[str, Any]) -> PinholeCamera:
        """Build from a ``cameras.json`` entry; raises InputError naming the missing field."""
        if not isinstance(d, Mapping):
            raise InputError(None, f"expected an object, got {type(d).__name__}", name)
        for key in ("K", "R", "t", "width", "height"):
            if key not in d:
                raise InputError(None, "missing", f"{name}.{key}")
        dist = d.get("distortion", [])
        if not isinstance(dist, list):
            raise InputError(
                None, f"expected a list of numbers, got {dist!r}", f"{name}.distortion"
            )
        return cls(name, d["K"], d["R"], d["t"], d["width"], d["height"], tuple(dist))
