"""``taskverify validate`` on a workspace: everything the stages would read, read as they
would read it, without decoding a frame.

Each episode's manifest is loaded and validated (every frame path resolved inside its
folder), each frame's image header is read and its size compared with its camera's in
``cameras.json``, and the JSON manifests of the later stages (trajectories, cut-outs, COCO
annotations, the model folder's manifest, metrics) are parsed. Reading headers, not pixels,
keeps it fast. The task specs a model folder keeps are checked by the caller
(``taskverify validate``), which may build their parts.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from taskverify.dataset.cameras import read_cameras
from taskverify.dataset.coco import read_coco
from taskverify.dataset.episode import Episode
from taskverify.dataset.io import (
    MAX_IMAGE_BYTES,
    _header_size,
    _image_kind,
    read_json,
    safe_relpath,
)
from taskverify.dataset.workspace import Workspace
from taskverify.errors import InputError

HEADER_BYTES = 1 << 16  # a JPEG's size marker sits in its first few kB


@dataclass
class WorkspaceCheck:
    """What :func:`check_workspace` read."""

    episodes: int = 0
    frames: int = 0
    unfinished: list[str] = field(default_factory=list)
    files: int = 0

    def summary(self) -> str:
        text = f"workspace: {self.episodes} episodes, {self.frames} frames, {self.files} manifests"
        if self.unfinished:
            text += f"; {len(self.unfinished)} unfinished episodes (a re-run of record redoes them)"
        return text


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from an image file's header, without decoding it.

    Raises
    ------
    InputError
        The file is missing, empty, over the byte limit, not a supported image, or its
        header holds no size.
    """
    try:
        nbytes = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(HEADER_BYTES)
            dims = _header_size(head, _image_kind(head))
            if dims is None and nbytes > len(head):  # the size marker further in
                dims = _header_size(head + f.read(), _image_kind(head))
    except FileNotFoundError as exc:
        raise InputError(path, "image file not found") from exc
    except OSError as exc:
        raise InputError(path, f"cannot read: {exc.strerror}") from exc
    if nbytes == 0:
        raise InputError(path, "image file is empty")
    if nbytes > MAX_IMAGE_BYTES:
        raise InputError(path, f"image file is {nbytes} bytes, over the {MAX_IMAGE_BYTES} limit")
    if _image_kind(head) is None:
        raise InputError(path, "not an image of a supported format")
    if dims is None:
        raise InputError(path, "image header is truncated or corrupt (no image size)")
    return dims


def check_episode(ep: Episode, sizes: dict[str, tuple[int, int]]) -> int:
    """Every frame (and mask) of ``ep`` exists, is an image, and is its camera's size;
    returns the number of frames."""
    for c in ep.cameras:
        if c not in sizes:
            raise InputError(ep.path, f"camera {c!r} is not in cameras.json", "cameras")
    for i, fr in enumerate(ep.frames):
        for kind in ("images", "masks"):
            for c, rel in (fr.get(kind) or {}).items():
                path = safe_relpath(ep.root, rel, ep.path)
                if image_size(path) != sizes[c]:
                    w, h = image_size(path)
                    raise InputError(
                        path,
                        f"expected {sizes[c][0]} x {sizes[c][1]} pixels (camera {c!r}), "
                        f"got {w} x {h}",
                        f"frames[{i}].{kind}.{c}",
                    )
    return len(ep)


def check_workspace(root: str | os.PathLike) -> WorkspaceCheck:
    """Validate a workspace as deeply as the stages would read it.

    Raises
    ------
    InputError
        The first problem found, naming its file (and key).
    """
    ws = Workspace(root)
    ws.check()
    out = WorkspaceCheck()
    rec = ws.root / "recordings"
    for task_dir in sorted(p for p in rec.iterdir() if p.is_dir()) if rec.is_dir() else []:
        cams_path = task_dir / "cameras.json"
        cams = read_cameras(cams_path) if cams_path.is_file() else {}
        sizes = {n: (c.width, c.height) for n, c in cams.items()}
        for kind_dir in sorted(p for p in task_dir.iterdir() if p.is_dir()):
            for ep_dir in sorted(p for p in kind_dir.iterdir() if p.is_dir()):
                if not (ep_dir / "episode.json").exists():
                    out.unfinished.append(str(ep_dir))
                    continue
                ep = Episode.load(ep_dir)
                if not cams:
                    raise InputError(cams_path, "missing: the episodes' cameras are not calibrated")
                out.frames += check_episode(ep, sizes)
                out.episodes += 1
    manifests = [
        *sorted(ws.root.glob("extraction/*/trajectories.json")),
        *sorted(ws.root.glob("extraction/*/cutouts.json")),
        *sorted(ws.root.glob("*/done*.json")),
        ws.root / "models" / "estimator.json",
        ws.root / "evaluation" / "metrics.json",
        ws.root / "evaluation" / "predictions.json",
    ]
    for path in manifests:
        if path.is_file():
            read_json(path)
            out.files += 1
    coco = ws.root / "synth" / "annotations.json"
    if coco.is_file():
        read_coco(coco)
        out.files += 1
    return out
