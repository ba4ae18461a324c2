"""``cameras.json``: the calibration of every camera of a recording.

Format::

    {"version": 1,
     "cameras": {"base": {"K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],
                          "R": [[...], [...], [...]], "t": [x, y, z],
                          "width": 400, "height": 320},
                 "side": {...}}}

``R, t`` map world points into the camera frame (OpenCV convention; see
:mod:`taskverify.geometry.camera`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path

from taskverify.dataset.io import read_json, write_json
from taskverify.errors import InputError
from taskverify.geometry.camera import PinholeCamera

CAMERAS_VERSION = 1


def write_cameras(path: str | os.PathLike, cameras: Mapping[str, PinholeCamera]) -> None:
    """Write ``cameras`` (camera name -> PinholeCamera) as ``cameras.json``, atomically."""
    write_json(
        path, {"version": CAMERAS_VERSION, "cameras": {n: c.to_dict() for n, c in cameras.items()}}
    )


def read_cameras(path: str | os.PathLike, required: Iterable[str] = ()) -> dict[str, PinholeCamera]:
    """Read and validate ``cameras.json``; ``required`` names cameras that must be there."""
    path = Path(path)
    doc = read_json(path)
    if not isinstance(doc, dict) or not isinstance(doc.get("cameras"), dict):
        raise InputError(path, 'expected an object with a "cameras" object', "cameras")
    if doc.get("version") != CAMERAS_VERSION:
        raise InputError(
            path,
            f"unsupported version {doc.get('version')!r} "
            f"(this taskverify reads version {CAMERAS_VERSION})",
            "version",
        )
    out: dict[str, PinholeCamera] = {}
    for name, entry in doc["cameras"].items():
        try:
            out[name] = PinholeCamera.from_dict(name, entry)
        except InputError as exc:
            raise InputError(path, exc.problem, f"cameras.{exc.field or name}") from exc
    for name in required:
        if name not in out:
            raise InputError(path, f"missing camera (have {sorted(out)})", f"cameras.{name}")
    if len(out) < 2:
        raise InputError(path, f"need at least two cameras, got {sorted(out)}", "cameras")
    return out
