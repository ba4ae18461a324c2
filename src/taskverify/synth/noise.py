"""Gaussian sensor noise as an albumentations transform, at a fraction of GaussNoise's cost.

Why not ``albumentations.GaussNoise``: it draws fresh normals for every image and converts
the whole image to floats, a large share of what an image may cost if synthesis is to keep
ahead of training (``benchmarks/bench_synth.py``). This transform draws its normals once (a
small bank of fields), and per image takes a random window of one, scales it by the drawn
standard deviation, upsamples it bilinearly from ``grain`` of the image's resolution to the
image (as GaussNoise's ``noise_scale_factor`` does) and adds it with OpenCV's saturating
add: about the noise of ``GaussNoise(std_range, noise_scale_factor=grain)``, per channel
(per-pixel spread and neighbour correlation). Its randomness comes from the Compose's
seeded generator, so a sample stays a function of its seed.
"""

from __future__ import annotations

import albumentations as A
import cv2
import numpy as np


class BankedGaussNoise(A.ImageOnlyTransform):
    """Add zero-mean Gaussian noise, per pixel and channel, to a uint8 RGB image.

    Parameters
    ----------
    std_range : (float, float)
        Range of the noise's standard deviation, as a fraction of 255 (as GaussNoise's).
    grain : float in (0, 1]
        Resolution the noise is drawn at, as a fraction of the image's (then upsampled
        bilinearly): 0.5 gives grains of about 2 pixels.
    fields : int
        Normal fields in the bank.
    p : float
        Probability of applying it.
    """

    def __init__(self, std_range=(0.01, 0.04), grain: float = 1.0, fields: int = 4, p: float = 0.5):
        super().__init__(p=p)
        lo, hi = (float(v) for v in std_range)
        if not (0.0 <= lo <= hi):
            raise ValueError(f"std_range must be 0 <= low <= high, got {std_range}")
        if not (0.0 < float(grain) <= 1.0):
            raise ValueError(f"grain must be in (0, 1], got {grain}")
        self.std_range = (lo, hi)
        self.grain = float(grain)
        self.fields = int(fields)
        self._bank: np.ndarray | None = None

    def _bank_for(self, h: int, w: int) -> np.ndarray:
        b = self._bank
        if b is None or b.shape[1] < h or b.shape[2] < w:
            rng = np.random.default_rng(20171024)  # fixed: the windows carry the randomness
            b = rng.standard_normal((self.fields, h + h // 2, w + w // 2, 3), dtype=np.float32)
            self._bank = b
        return b

    def _size(self, h: int, w: int) -> tuple[int, int]:
        return max(1, int(h * self.grain)), max(1, int(w * self.grain))

    def get_params_dependent_on_data(self, params, data):
        h, w = self._size(*params["shape"][:2])
        bank = self._bank_for(h, w)
        return {
            "field": self.py_random.randrange(self.fields),
            "y0": self.py_random.randrange(bank.shape[1] - h + 1),
            "x0": self.py_random.randrange(bank.shape[2] - w + 1),
            "std": self.py_random.uniform(*self.std_range) * 255.0,
        }

    def apply(self, img, field: int, y0: int, x0: int, std: float, **params):
        h, w = self._size(*img.shape[:2])
        noise = self._bank_for(h, w)[field, y0 : y0 + h, x0 : x0 + w, : img.shape[2]]
        noise = noise * np.float32(std)
        if (h, w) != img.shape[:2]:
            noise = cv2.resize(noise, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_LINEAR)
        return cv2.add(img, noise.reshape(img.shape), dtype=cv2.CV_8U)

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_bank"] = None  # remade on first use: workers need not receive it
        return state

    def get_transform_init_args_names(self):
        return ("std_range", "grain", "fields")
