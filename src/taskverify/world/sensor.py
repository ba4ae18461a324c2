"""A camera sensor model applied after rendering (NumPy + OpenCV).

TinyRenderer's frames are perfectly sharp and noise-free; a real camera's are not. Each
episode draws a sensor "style" (white balance, exposure, blur, noise level, vignetting)
and every frame then gets, in this order: exposure and white-balance gains, a Gaussian blur
(optics and demosaicing), vignetting, and signal-dependent Gaussian noise (shot plus read
noise), clipped to uint8. Masks and ground truth are not affected.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensorStyle:
    """One camera's imperfections for one episode.

    Attributes
    ----------
    gains : tuple of 3 floats
        Per-channel gain (exposure times white balance), around 1.
    blur_sigma : float
        Gaussian blur, pixels.
    read_noise : float
        Noise standard deviation at black, intensity levels (0-255).
    shot_noise : float
        Extra noise standard deviation at white, intensity levels.
    vignette : float
        Relative darkening at the image corners, in [0, 1).
    """

    gains: tuple[float, float, float] = (1.0, 1.0, 1.0)
    blur_sigma: float = 0.7
    read_noise: float = 1.5
    shot_noise: float = 2.5
    vignette: float = 0.1

    @classmethod
    def sample(cls, rng: np.random.Generator) -> SensorStyle:
        """One episode's style, drawn from ``rng``."""
        exposure = rng.uniform(0.92, 1.06)
        wb = rng.normal(1.0, 0.025, 3)
        return cls(
            gains=tuple((exposure * wb).tolist()),
            blur_sigma=float(rng.uniform(0.5, 0.9)),
            read_noise=float(rng.uniform(1.0, 2.5)),
            shot_noise=float(rng.uniform(1.5, 3.5)),
            vignette=float(rng.uniform(0.05, 0.18)),
        )


@functools.lru_cache(maxsize=8)
def _radius2(width: int, height: int) -> np.ndarray:
    """Squared normalised distance from the image centre (1 at the edge midpoints), (H, W, 1)."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    r2 = ((xx - (width - 1) / 2) / (width / 2)) ** 2 + ((yy - (height - 1) / 2) / (height / 2)) ** 2
    r2.setflags(write=False)
    return r2[..., None]


def apply_sensor(image: np.ndarray, style: SensorStyle, rng: np.random.Generator) -> np.ndarray:
    """Return ``image`` (H, W, 3) uint8 as the camera would have recorded it, (H, W, 3) uint8."""
    import cv2

    img = image.astype(np.float32) * np.asarray(style.gains, np.float32)
    if style.blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), style.blur_sigma)
    if style.vignette > 0:
        img *= 1.0 - (style.vignette / 2.0) * _radius2(img.shape[1], img.shape[0])
    sigma = style.read_noise + style.shot_noise * np.sqrt(np.clip(img, 0, 255) / 255.0)
    # OpenCV's normal generator, much faster than NumPy's; it is re-seeded from ``rng``
    # for every frame, so the noise stays reproducible
    noise = np.empty(img.shape, np.float32)
    cv2.setRNGSeed(int(rng.integers(2**31 - 1)))
    cv2.randn(noise, 0.0, 1.0)
    img += noise * sigma
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
