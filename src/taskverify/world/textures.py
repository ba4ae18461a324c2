"""Procedural textures (pure NumPy): part finishes and table cloths.

Every texture is an ``S x S x 3`` uint8 RGB array generated from a seed, so a scene is
reproducible. The world writes them to PNG files in a private temporary folder and loads
them with ``loadTexture`` (PyBullet only takes files).

Table cloths (:data:`CLOTHS`): ``plain`` (a woven plain colour), ``checker``, ``stripes``,
``plaid``, ``wood``, ``speckle``, ``noise`` (blotchy fabric). The training scene (condition
``same``) always uses :func:`training_cloth`, a light wooden table top; the other conditions
draw a different cloth (or one of the user's ``--backgrounds`` images).
"""

from __future__ import annotations

import numpy as np

CLOTHS = ("plain", "checker", "stripes", "plaid", "wood", "speckle", "noise")
TEXTURE_SIZE = 1024  # texels across the table top (TinyRenderer samples the nearest)


def _to_uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Value noise in [0, 1], shape (size, size): a coarse random grid, bilinearly upsampled."""
    import cv2

    grid = rng.random((cells + 1, cells + 1)).astype(np.float32)
    return cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC).clip(0, 1)


def part_texture(kind: str, color, color2, rng: np.random.Generator, size: int = 64) -> np.ndarray:
    """A part's surface finish: ``stripes`` or ``speckle`` in ``color`` and ``color2``.

    Returns an RGB uint8 array of shape (size, size, 3).
    """
    c1 = np.asarray(color, float)[:3]
    c2 = np.asarray(color2 if color2 is not None else 0.6 * c1, float)[:3]
    yy, xx = np.mgrid[0:size, 0:size]
    if kind == "stripes":
        period = size / 4.0
        t = ((xx + 0.5 * yy) % period) < period * 0.45
    elif kind == "speckle":
        t = rng.random((size, size)) < 0.22
    else:
        raise ValueError(f"unknown part texture {kind!r}")
    img = np.where(t[..., None], c2, c1)
    return _to_uint8(img)


def _random_color(rng: np.random.Generator, lo: float = 0.15, hi: float = 0.9) -> np.ndarray:
    import colorsys

    h = rng.random()
    s = rng.uniform(0.15, 0.75)
    v = rng.uniform(lo, hi)
    return np.array(colorsys.hsv_to_rgb(h, s, v))


def cloth_texture(kind: str, rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A table-cloth texture of the given kind with random colours, RGB uint8 (size, size, 3).

    The texture spans the whole table top (1.5 x 1.4 m), so one texel is ~1.5 mm.
    """
    c1 = _random_color(rng)
    c2 = _random_color(rng)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    fine = rng.normal(0.0, 0.025, (size, size, 1))  # weave
    if kind == "plain":
        img = c1 + 0.0 * xx[..., None]
    elif kind == "checker":
        n = rng.integers(6, 16)
        t = ((xx * n // size + yy * n // size) % 2).astype(bool)
        img = np.where(t[..., None], c1, c2)
    elif kind == "stripes":
        period = size / rng.integers(8, 24)
        ang = rng.uniform(0, np.pi)
        u = xx * np.cos(ang) + yy * np.sin(ang)
        t = (u % period) < period * rng.uniform(0.3, 0.6)
        img = np.where(t[..., None], c1, c2)
    elif kind == "plaid":
        period = size / rng.integers(5, 12)
        a = ((xx % period) < period * 0.3).astype(float)
        b = ((yy % period) < period * 0.3).astype(float)
        w = (0.5 * a + 0.5 * b)[..., None]
        img = (1 - w) * c1 + w * c2
    elif kind == "wood":
        img = _wood(rng, size, c1)
    elif kind == "speckle":
        t = rng.random((size, size)) < rng.uniform(0.05, 0.3)
        img = np.where(t[..., None], c2, c1)
    elif kind == "noise":
        n = _smooth_noise(rng, size, int(rng.integers(4, 12)))[..., None]
        img = (1 - n) * c1 + n * c2
    else:
        raise ValueError(f"unknown cloth {kind!r}; cloths are {CLOTHS}")
    return _to_uint8(np.asarray(img, float) * (1.0 + fine))


def _wood(rng: np.random.Generator, size: int, base: np.ndarray | None = None) -> np.ndarray:
    """Planks along the texture's u (the table's x), each with its own tone and a fine,
    slightly wavy grain; dark seams between planks."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64)
    base = np.array([0.78, 0.62, 0.44]) if base is None else np.asarray(base, float)
    n_planks = int(rng.integers(7, 11))
    plank = np.floor(yy / size * n_planks).astype(int)
    tone = rng.uniform(0.88, 1.08, n_planks)[plank]
    shift = rng.uniform(0, size, n_planks)[plank]
    warp = _smooth_noise(rng, size, 5) * 40.0 + _smooth_noise(rng, size, 17) * 8.0
    freq = rng.uniform(0.7, 1.3, n_planks)[plank]
    phase = (yy + warp + 0.04 * (xx + shift)) * freq / size * 2 * np.pi * 60
    grain = np.sin(phase) * np.sin(phase * 0.37 + 1.0)
    streak = _smooth_noise(rng, size, 60)
    t = (0.5 + 0.22 * grain + 0.25 * (streak - 0.5))[..., None].clip(0, 1)
    img = base * tone[..., None] * (1.0 - 0.16 * t)
    seam = (yy / size * n_planks) % 1.0
    img[(seam < 0.012) | (seam > 0.988)] *= 0.62
    return img


def training_cloth(size: int = TEXTURE_SIZE) -> np.ndarray:
    """The fixed table top of the training scene (condition ``same``): light wood."""
    rng = np.random.default_rng(20170924)
    img = _wood(rng, size, np.array([0.80, 0.68, 0.52]))
    return _to_uint8(img * (1.0 + rng.normal(0.0, 0.015, (size, size, 1))))


def image_cloth(
    image: np.ndarray, rng: np.random.Generator, size: int = TEXTURE_SIZE
) -> np.ndarray:
    """A user's background image as a table cloth: a random crop, resized to (size, size)."""
    import cv2

    h, w = image.shape[:2]
    side = int(min(h, w) * rng.uniform(0.6, 1.0))
    y0 = int(rng.integers(0, h - side + 1))
    x0 = int(rng.integers(0, w - side + 1))
    crop = image[y0 : y0 + side, x0 : x0 + side]
    return cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA)
