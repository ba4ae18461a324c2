"""Atomic file writing and validated reading of JSON and images.

Every writer writes to a temporary file in the destination folder and renames it over the
final name (``os.replace`` is atomic on POSIX), so an interrupted run never leaves a
half-written file under a final name. Readers raise :class:`InputError` naming the file.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from taskverify.errors import InputError

# Refuse images larger than this before decoding them (decompression bombs).
MAX_IMAGE_PIXELS = 8192 * 8192
MAX_IMAGE_BYTES = 256 * 1024 * 1024


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes(path: str | os.PathLike, data: bytes, durable: bool = False) -> None:
    """Write ``data`` to ``path`` atomically.

    The rename makes the write atomic for readers and against a killed process. With
    ``durable`` the data is also forced to disk before the rename, so it survives a power
    cut; manifests (JSON) are written so, bulk images are not (an fsync per image would cost
    more than encoding it).
    """
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)
        if durable:
            f.flush()
            os.fsync(f.fileno())


def write_text(path: str | os.PathLike, text: str, durable: bool = True) -> None:
    write_bytes(path, text.encode("utf-8"), durable=durable)


def _json_default(o: Any):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"cannot write {type(o).__name__} as JSON")


def write_json(path: str | os.PathLike, obj: Any, indent: int | None = 1) -> None:
    """Write ``obj`` as JSON atomically; NaN and inf are refused (not valid JSON)."""
    text = json.dumps(obj, indent=indent, default=_json_default, allow_nan=False)
    write_text(path, text + "\n")


def _reject_constant(name: str):
    raise ValueError(f"{name} is not valid JSON")


def read_json(path: str | os.PathLike) -> Any:
    """Read a JSON file; a missing, unreadable, truncated or NaN-bearing file -> InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read: {exc}") from exc
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        what = "truncated" if exc.pos >= len(text.rstrip()) else "malformed"
        raise InputError(
            path, f"{what} JSON at line {exc.lineno} column {exc.colno}: {exc.msg}"
        ) from exc
    except ValueError as exc:
        raise InputError(path, str(exc)) from exc


def write_image(path: str | os.PathLike, image: np.ndarray, quality: int = 95) -> None:
    """Write an RGB (H, W, 3) or single-channel (H, W) uint8 image; format from the suffix."""
    import cv2

    path = Path(path)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError(
            f"{path}: expected a uint8 (H, W) or (H, W, 3) image, got {image.dtype} {image.shape}"
        )
    arr = image[..., ::-1] if image.ndim == 3 else image  # RGB -> BGR for OpenCV
    params = (
        [cv2.IMWRITE_JPEG_QUALITY, quality]
        if path.suffix.lower() in (".jpg", ".jpeg")
        else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    )
    ok, buf = cv2.imencode(path.suffix, np.ascontiguousarray(arr), params)
    if not ok:
        raise ValueError(f"{path}: OpenCV could not encode the image")
    write_bytes(path, buf.tobytes())


def read_image(
    path: str | os.PathLike, grayscale: bool = False, size: tuple[int, int] | None = None
) -> np.ndarray:
    """Read an image as RGB uint8 (H, W, 3), or (H, W) with ``grayscale``.

    Truncated or corrupt files, files that are not images, and images over
    ``MAX_IMAGE_PIXELS`` (checked from the header, before decoding) raise InputError.
    ``size`` = (width, height) is checked when given.
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "image file not found")
    nbytes = path.stat().st_size
    if nbytes == 0:
        raise InputError(path, "image file is empty")
    if nbytes > MAX_IMAGE_BYTES:
        raise InputError(path, f"image file is {nbytes} bytes, over the {MAX_IMAGE_BYTES} limit")
    data = path.read_bytes()
    dims = _header_size(data)
    if dims is not None and dims[0] * dims[1] > MAX_IMAGE_PIXELS:
        raise InputError(
            path, f"image is {dims[0]} x {dims[1]} pixels, over the {MAX_IMAGE_PIXELS}-pixel limit"
        )
    if not _complete(data):
        raise InputError(path, "image file is truncated or corrupt")
    flag = cv2.IMREAD_GRAYSCALE if grayscale else cv2.IMREAD_COLOR
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if img is None:
        raise InputError(path, "not a readable image (truncated, corrupt or unknown format)")
    if not grayscale:
        img = np.ascontiguousarray(img[..., ::-1])
    if size is not None and (img.shape[1], img.shape[0]) != tuple(size):
        raise InputError(
            path, f"expected {size[0]} x {size[1]} pixels, got {img.shape[1]} x {img.shape[0]}"
        )
    return img


def _header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG or JPEG header without decoding, or None."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 9 < len(data):
            if data[i] != 0xFF:
                return None
            marker = data[i + 1]
            seg = int.from_bytes(data[i + 2 : i + 4], "big")
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                h = int.from_bytes(data[i + 5 : i + 7], "big")
                w = int.from_bytes(data[i + 7 : i + 9], "big")
                return w, h
            i += 2 + seg
    return None


def _complete(data: bytes) -> bool:
    """False for a PNG without its IEND chunk or a JPEG without its end-of-image marker.

    OpenCV decodes a truncated file into a partly grey image without complaint, so the
    ends are checked here.
    """
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return data.rstrip(b"\x00")[-12:-8] == b"\x00\x00\x00\x00" and b"IEND" in data[-12:]
    if data[:2] == b"\xff\xd8":
        return b"\xff\xd9" in data[-16:]
    return True


def require_finite_json(obj: Any, path: str | os.PathLike, where: str = "") -> None:
    """Raise InputError if any number in a parsed JSON value is not finite."""
    if isinstance(obj, float) and not math.isfinite(obj):
        raise InputError(path, "NaN or inf", where or None)
    if isinstance(obj, dict):
        for k, v in obj.items():
            require_finite_json(v, path, f"{where}.{k}" if where else str(k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            require_finite_json(v, path, f"{where}[{i}]")


def safe_relpath(root: str | os.PathLike, rel: str, source: str | os.PathLike) -> Path:
    """Resolve a path found inside a manifest; refuse absolute paths and escapes via '..'."""
    if not isinstance(rel, str) or not rel:
        raise InputError(source, f"expected a relative path, got {rel!r}")
    p = Path(rel)
    if p.is_absolute() or ".." in p.parts:
        raise InputError(source, f"path {rel!r} must be relative and stay inside {root}")
    return Path(root) / p
