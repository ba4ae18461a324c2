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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# Written files get the mode a plain open() would give them (0666 minus the user's umask),
# not mkstemp's private 0600, so a report or model folder can be shared as it is.
FILE_MODE = 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, FILE_MODE)
    finally:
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
    """Write ``text`` as UTF-8, atomically (:func:`write_bytes`)."""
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


def _parse_float(text: str) -> float:
    x = float(text)
    if not math.isfinite(x):
        raise ValueError(f"number {text[:20]} is out of range")
    return x


def _parse_int(text: str) -> int:
    # an integer beyond 64 bits is no count, index or seed of ours, and would overflow
    # the float conversions downstream
    x = int(text)
    if not -(2**63) <= x < 2**63:
        raise ValueError(f"integer {text[:20]}... is out of range")
    return x


def read_json(path: str | os.PathLike) -> Any:
    """Read a JSON file; a missing, unreadable, truncated or NaN-bearing file -> InputError.

    ``NaN``, ``Infinity``, numbers beyond the float range (``1e400``) and integers beyond
    64 bits are refused.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read: {exc}") from exc
    try:
        return json.loads(
            text, parse_constant=_reject_constant, parse_float=_parse_float, parse_int=_parse_int
        )
    except RecursionError as exc:
        raise InputError(path, "JSON nested too deeply") from exc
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


IMAGE_FORMATS = ("PNG", "JPEG", "BMP", "WebP", "TIFF")


def read_image(
    path: str | os.PathLike, grayscale: bool = False, size: tuple[int, int] | None = None
) -> np.ndarray:
    """Read an image as RGB uint8 (H, W, 3), or (H, W) with ``grayscale``.

    Accepted: PNG, JPEG, BMP, WebP and TIFF files (told by their content, not their name),
    at most ``MAX_IMAGE_BYTES`` bytes and ``MAX_IMAGE_PIXELS`` pixels. The size is read from
    the file's header and checked *before* decoding (decompression bombs); files of other
    formats, truncated or corrupt files, and files that are not images raise InputError.
    ``size`` = (width, height) is checked when given.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "image file not found")
    nbytes = path.stat().st_size
    if nbytes == 0:
        raise InputError(path, "image file is empty")
    if nbytes > MAX_IMAGE_BYTES:
        raise InputError(path, f"image file is {nbytes} bytes, over the {MAX_IMAGE_BYTES} limit")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc}") from exc
    return decode_image(data, path, grayscale=grayscale, size=size)


def decode_image(
    data: bytes,
    name: str | os.PathLike,
    grayscale: bool = False,
    size: tuple[int, int] | None = None,
) -> np.ndarray:
    """Decode an image file's bytes with the checks of :func:`read_image`, for images
    that arrive in memory rather than as files (a ROS bag's compressed image messages).

    Parameters
    ----------
    data : bytes
        The encoded image (PNG, JPEG, BMP, WebP or TIFF, told by its content).
    name : str or path
        What the errors name: the file or message the bytes came from.
    grayscale : bool
        Decode as (H, W) instead of RGB (H, W, 3).
    size : (width, height), optional
        The expected size; another is an InputError.

    Raises
    ------
    InputError
        Over ``MAX_IMAGE_BYTES`` or ``MAX_IMAGE_PIXELS``, of another format, truncated or
        corrupt, or of another size.
    """
    import cv2

    path = name
    if len(data) == 0:
        raise InputError(path, "image is empty")
    if len(data) > MAX_IMAGE_BYTES:
        raise InputError(path, f"image is {len(data)} bytes, over the {MAX_IMAGE_BYTES} limit")
    kind = _image_kind(data)
    if kind is None:
        raise InputError(path, f"not an image of a supported format ({', '.join(IMAGE_FORMATS)})")
    dims = _header_size(data, kind)
    if dims is None or dims[0] <= 0 or dims[1] <= 0:
        raise InputError(path, f"{kind} header is truncated or corrupt (no image size)")
    if dims[0] * dims[1] > MAX_IMAGE_PIXELS:
        raise InputError(
            path, f"image is {dims[0]} x {dims[1]} pixels, over the {MAX_IMAGE_PIXELS}-pixel limit"
        )
    if not _complete(data, kind):
        raise InputError(path, "image file is truncated or corrupt")
    flag = cv2.IMREAD_GRAYSCALE if grayscale else cv2.IMREAD_COLOR
    try:
        if kind == "JPEG":
            img, warning = _decode_jpeg(data, flag)
            if warning:
                raise InputError(path, f"corrupt JPEG data ({warning})")
        else:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    except cv2.error as exc:
        raise InputError(path, f"not a readable {kind} image ({error_line(exc)})") from exc
    if img is None or img.size == 0:
        raise InputError(path, f"not a readable {kind} image (truncated or corrupt)")
    if img.dtype != np.uint8:  # 16-bit PNG or TIFF
        img = (img // 257).astype(np.uint8) if img.dtype == np.uint16 else None
        if img is None:
            raise InputError(path, "expected 8 or 16 bits per channel")
    if not grayscale:
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        img = np.ascontiguousarray(img[..., ::-1])
    if size is not None and (img.shape[1], img.shape[0]) != tuple(size):
        raise InputError(
            path, f"expected {size[0]} x {size[1]} pixels, got {img.shape[1]} x {img.shape[0]}"
        )
    return img


# What libjpeg says, through OpenCV, of a JPEG whose data ends early or is damaged; it
# then returns an image whose missing part is grey, and says so only on stderr.
_JPEG_WARNINGS = ("Corrupt JPEG data", "Premature end of JPEG", "Invalid JPEG", "Bogus")


def _decode_jpeg(data: bytes, flag: int) -> tuple[np.ndarray | None, str]:
    """Decode a JPEG with OpenCV and catch libjpeg's warnings, which OpenCV only prints to
    the process's stderr (file descriptor 2): it is pointed at a temporary file for the
    decode. Returns (image, the warning or ""); other text printed meanwhile is passed on.
    No library that reads JPEG exposes these warnings to Python (Pillow ignores them), so
    they are caught where they are printed."""
    import sys

    import cv2

    with tempfile.TemporaryFile() as err:
        sys.stderr.flush()
        saved = os.dup(2)
        try:
            os.dup2(err.fileno(), 2)
            img = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        err.seek(0)
        text = err.read().decode("utf-8", "replace")
    warning = ""
    for line in text.splitlines():
        if any(w in line for w in _JPEG_WARNINGS):
            warning = warning or line.strip()
        elif line.strip():
            print(line, file=sys.stderr)
    return img, warning


def error_line(exc: BaseException) -> str:
    """The last non-empty line of an exception's message (its gist), for one-line errors."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[-1] if lines else type(exc).__name__


def _image_kind(data: bytes) -> str | None:
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "PNG"
    if data[:2] == b"\xff\xd8":
        return "JPEG"
    if data[:2] == b"BM":
        return "BMP"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "WebP"
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return "TIFF"
    return None


def _header_size(data: bytes, kind: str | None = None) -> tuple[int, int] | None:
    """(width, height) from an image file's header without decoding, or None."""
    kind = kind or _image_kind(data)
    n = len(data)
    if kind == "PNG" and n >= 24 and data[12:16] == b"IHDR":
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if kind == "JPEG":
        i = 2
        while i + 9 < n:
            if data[i] != 0xFF:
                return None
            marker = data[i + 1]
            if marker == 0xFF:  # fill byte
                i += 1
                continue
            seg = int.from_bytes(data[i + 2 : i + 4], "big")
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                h = int.from_bytes(data[i + 5 : i + 7], "big")
                w = int.from_bytes(data[i + 7 : i + 9], "big")
                return w, h
            if seg < 2:
                return None
            i += 2 + seg
        return None
    if kind == "BMP" and n >= 26:
        dib = int.from_bytes(data[14:18], "little")
        if dib == 12:
            return int.from_bytes(data[18:20], "little"), int.from_bytes(data[20:22], "little")
        w = int.from_bytes(data[18:22], "little", signed=True)
        h = int.from_bytes(data[22:26], "little", signed=True)
        return (abs(w), abs(h)) if w > 0 and h != 0 else None
    if kind == "WebP" and n >= 30:
        chunk = data[12:16]
        if chunk == b"VP8 ":
            w = int.from_bytes(data[26:28], "little") & 0x3FFF
            h = int.from_bytes(data[28:30], "little") & 0x3FFF
            return w, h
        if chunk == b"VP8L" and data[20] == 0x2F:
            bits = int.from_bytes(data[21:25], "little")
            return 1 + (bits & 0x3FFF), 1 + ((bits >> 14) & 0x3FFF)
        if chunk == b"VP8X":
            return 1 + int.from_bytes(data[24:27], "little"), 1 + int.from_bytes(
                data[27:30], "little"
            )
        return None
    if kind == "TIFF":
        return _tiff_size(data)
    return None


def _tiff_size(data: bytes) -> tuple[int, int] | None:
    """Width and height of the first image of a TIFF file (tags 256 and 257)."""
    order = "little" if data[:2] == b"II" else "big"
    off = int.from_bytes(data[4:8], order)
    if off + 2 > len(data):
        return None
    count = int.from_bytes(data[off : off + 2], order)
    dims: dict[int, int] = {}
    for k in range(count):
        e = off + 2 + 12 * k
        if e + 12 > len(data):
            return None
        tag = int.from_bytes(data[e : e + 2], order)
        typ = int.from_bytes(data[e + 2 : e + 4], order)
        if tag in (256, 257):
            width = 2 if typ == 3 else 4
            dims[tag] = int.from_bytes(data[e + 8 : e + 8 + width], order)
    if 256 in dims and 257 in dims:
        return dims[256], dims[257]
    return None


def _complete(data: bytes, kind: str | None = None) -> bool:
    """False for a PNG without its IEND chunk, a JPEG without its end-of-image marker, or a
    BMP or WebP shorter than its header says.

    OpenCV decodes a truncated file into a partly grey image without complaint, so the
    ends are checked here.
    """
    kind = kind or _image_kind(data)
    if kind == "PNG":
        return data.rstrip(b"\x00")[-12:-8] == b"\x00\x00\x00\x00" and b"IEND" in data[-12:]
    if kind == "JPEG":
        return b"\xff\xd9" in data[-16:]
    if kind == "BMP":
        declared = int.from_bytes(data[2:6], "little")
        return declared <= len(data)
    if kind == "WebP":
        return int.from_bytes(data[4:8], "little") + 8 <= len(data)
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
    """Resolve a path found inside a manifest; refuse absolute paths, escapes via '..', and
    paths that leave ``root`` through a symbolic link (the file or a folder on its way),
    resolved with :func:`os.path.realpath` as the reader would open it.

    Returns ``root / rel`` (not resolved), so that messages name the path as written.
    """
    if not isinstance(rel, str) or not rel:
        raise InputError(source, f"expected a relative path, got {rel!r}")
    p = Path(rel)
    if p.is_absolute() or ".." in p.parts or "\x00" in rel:
        raise InputError(source, f"path {rel!r} must be relative and stay inside {root}")
    try:
        real_root = os.path.realpath(root)
        real = os.path.realpath(Path(root) / p)
    except (OSError, ValueError) as exc:
        raise InputError(source, f"path {rel!r}: {exc}") from exc
    if os.path.commonpath([real_root, real]) != real_root:
        raise InputError(source, f"path {rel!r} leads outside {root} (through a link)")
    return Path(root) / p
