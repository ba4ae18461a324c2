"""Camera images of the simulated cell: TinyRenderer frames, label masks, the sensor.

Frames are rendered on the CPU by PyBullet's TinyRenderer in DIRECT mode, lit as the
scene's :class:`~taskverify.world.scene.SceneStyle` says, with shadows; the segmentation
buffer becomes a label mask through the scene's :attr:`~SceneBodies.labels`, and the
sensor model of :mod:`taskverify.world.sensor` (noise, blur, ...) is applied per camera.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from taskverify.geometry.camera import PinholeCamera
from taskverify.world.scene import SceneBodies, SceneStyle, bump_camera
from taskverify.world.sensor import SensorStyle, apply_sensor

NEAR, FAR = 0.02, 6.0  # the renderer's clipping planes, metres


@dataclass
class Observation:
    """One frame: images and label masks per camera, and its ground truth."""

    images: dict[str, np.ndarray]
    masks: dict[str, np.ndarray]
    truth: dict[str, Any]


class Renderer:
    """The cell's cameras and what they see.

    Parameters
    ----------
    client : pybullet_utils.bullet_client.BulletClient
        The connected simulation.
    scene : SceneBodies
        Gives the label of each body in the segmentation buffer.
    cameras : dict of str to PinholeCamera
        Nominal calibration.
    style : SceneStyle
        The first look (light) of the scene.
    sensor_noise : bool
        Apply the sensor model to rendered frames.
    shadows : bool
        TinyRenderer shadows.

    Attributes
    ----------
    cameras, render_cameras : dict of str to PinholeCamera
        Nominal calibration, and the cameras that actually render (bumped under the
        ``camera`` condition, else the same).
    sensor_styles : dict of str to SensorStyle
        Each camera's sensor.
    """

    def __init__(
        self,
        client,
        scene: SceneBodies,
        cameras: dict[str, PinholeCamera],
        style: SceneStyle,
        *,
        sensor_noise: bool,
        shadows: bool,
    ):
        self.client = client
        self.scene = scene
        self.cameras = dict(cameras)
        self.render_cameras = dict(cameras)
        self.style = style
        self.sensor_noise = sensor_noise
        self.shadows = shadows
        self.sensor_styles = {n: SensorStyle() for n in cameras}
        self._rng = np.random.default_rng(0)

    def restyle(self, style: SceneStyle, rng: np.random.Generator) -> None:
        """Take ``style``'s light and camera tilt, and draw each camera's sensor and the
        sensor noise's seed from ``rng`` (the order the recordings were made with)."""
        self.style = style
        tilt = style.camera_tilt_deg
        self.render_cameras = {
            n: bump_camera(c, tilt, rng) if tilt else c for n, c in self.cameras.items()
        }
        self.sensor_styles = {n: SensorStyle.sample(rng) for n in self.cameras}
        self._rng = np.random.default_rng(rng.integers(2**63))

    def seed(self, seed) -> None:
        """Re-seed the sensor noise."""
        self._rng = np.random.default_rng(seed)

    def raw(self, cam: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
        """``cam``'s view without the sensor: RGB (H, W, 3) uint8 and labels (H, W) uint8."""
        s = self.style
        light = np.asarray(s.light_direction)
        out = self.client.getCameraImage(
            cam.width,
            cam.height,
            viewMatrix=cam.gl_view_matrix(),
            projectionMatrix=cam.gl_projection_matrix(NEAR, FAR, pixel_center=0.0),
            lightDirection=(light * 3.0).tolist(),
            lightColor=list(s.light_color),
            lightDistance=3.0,
            shadow=1 if self.shadows else 0,
            lightAmbientCoeff=s.ambient,
            lightDiffuseCoeff=s.diffuse,
            lightSpecularCoeff=s.specular,
            renderer=self.client.ER_TINY_RENDERER,
        )
        w, h, rgba, _depth, seg = out
        rgb = np.asarray(rgba, np.uint8).reshape(h, w, 4)[..., :3]
        seg = np.asarray(seg, np.int64).reshape(h, w)
        lut = self.scene.labels
        return rgb, lut[np.clip(seg + 1, 0, len(lut) - 1)]

    def _sensor(self, rgb: np.ndarray, style: SensorStyle) -> np.ndarray:
        if not self.sensor_noise:
            return np.ascontiguousarray(rgb)
        return apply_sensor(rgb, style, self._rng)

    def frames(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Every camera's RGB frame (H, W, 3) uint8 through its sensor, and its label mask
        (H, W) uint8, by camera name."""
        images, masks = {}, {}
        for name, cam in self.render_cameras.items():
            rgb, labels = self.raw(cam)
            images[name] = self._sensor(rgb, self.sensor_styles[name])
            masks[name] = labels
        return images, masks

    def render_camera(self, cam: PinholeCamera, supersample: int = 1) -> np.ndarray:
        """One RGB frame (H, W, 3) uint8 of any camera ``cam`` with the sensor of the spec
        camera of its name. With ``supersample`` = n the scene is drawn at n times the size
        and area-averaged, as a sensor integrates light over each pixel (TinyRenderer
        samples one point per pixel, which leaves edges jagged)."""
        import cv2

        n = int(supersample)
        big = cam
        if n > 1:
            K = cam.K.copy()
            K[:2, :2] *= n
            K[:2, 2] = n * K[:2, 2] + (n - 1) / 2.0  # pixel centres of the small image
            big = PinholeCamera(cam.name, K, cam.R, cam.t, cam.width * n, cam.height * n)
        rgb, _ = self.raw(big)
        if n > 1:
            rgb = cv2.resize(rgb, cam.size, interpolation=cv2.INTER_AREA)
        return self._sensor(rgb, self.sensor_styles.get(cam.name, SensorStyle()))
