"""Recorded episodes: frames from every camera, optional masks, per-frame ground truth.

On disk, one folder per episode (the recorder names them ``<instance>-<condition>-NN``)::

    <episode>/episode.json
    <episode>/<camera>/000000.jpg ...         RGB frames (.jpg or .png)
    <episode>/<camera>/000000_mask.png ...    optional label masks (values in mask_labels)

``episode.json`` (version 1)::

    {"version": 1, "task": "insertion", "instance": "red_square_peg", "split": "learned",
     "kind": "demo" | "success" | "eval" | "trial" | "background", "condition": "same",
     "seed": 0, "cameras": ["base", "side"],
     "mask_labels": {"object": 1, "target": 2, "hand": 3, "robot": 4, "clutter": 5,
                     "marker": 6},
     "frames": [{"index": 0, "time": 0.0,
                 "images": {"base": "base/000000.jpg", "side": "side/000000.jpg"},
                 "masks": {"base": "base/000000_mask.png", ...},          # optional
                 "truth": {...}}],                                         # optional
     ...}                                                                  # extra keys

Extra top-level keys are allowed; the simulator writes ``config_hash`` (of the settings
that made it, for resuming), ``holder`` (``"hand"`` or ``"robot"``), ``record_format`` and
``segments`` (per frame: ``approach``, ``transit``, ``hover``, ``touch``, ``insert``,
``hold``, ``retreat``, ...).

``truth`` (written by the simulator; a user's recording has none)::

    {"object_pose": {"position": [x, y, z], "quaternion": [x, y, z, w]},
     "target_pose": {...}, "success": false, "phase": 0.42,        # phase may be null
     "views": {"base": {"object": {"x": .., "y": .., "theta": .., "box": [x0, y0, x1, y1],
                                   "visible": true, "visible_fraction": 0.93,
                                   "pixels": 1016},
                        "target": {...},
                        "success": {"box": [...] | null, "visible": false}}}}

``x, y`` is the projection of the part's geometric centre, ``theta`` the image angle of its
long axis wrapped to the task's symmetry order, ``box`` the tight box of its visible mask
pixels (:func:`taskverify.geometry.mask_box`), ``pixels`` the visible pixel count; the
success box is the union of object and target masks when the task is done, else null.

The manifest is written last (atomically), so a folder without ``episode.json`` is an
unfinished episode that a resumed run redoes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from taskverify.dataset.io import read_image, read_json, safe_relpath, write_image, write_json
from taskverify.errors import InputError

EPISODE_VERSION = 1
KINDS = ("demo", "success", "eval", "trial", "background")


@dataclass
class Episode:
    """A validated episode manifest; frames are read from disk on demand."""

    root: Path
    meta: dict[str, Any]

    @property
    def path(self) -> Path:
        return self.root / "episode.json"

    @property
    def task(self) -> str:
        return self.meta["task"]

    @property
    def instance(self) -> str:
        return self.meta["instance"]

    @property
    def split(self) -> str:
        return self.meta["split"]

    @property
    def kind(self) -> str:
        return self.meta["kind"]

    @property
    def cameras(self) -> list[str]:
        return list(self.meta["cameras"])

    @property
    def frames(self) -> list[dict[str, Any]]:
        return self.meta["frames"]

    def __len__(self) -> int:
        return len(self.frames)

    def image(self, index: int, camera: str, size: tuple[int, int] | None = None) -> np.ndarray:
        """RGB frame ``index`` of ``camera``, (H, W, 3) uint8; with ``size`` = (width,
        height), a frame of another size is an InputError naming its file."""
        rel = self.frames[index]["images"][camera]
        return read_image(safe_relpath(self.root, rel, self.path), size=size)

    def images(
        self, index: int, sizes: dict[str, tuple[int, int]] | None = None
    ) -> dict[str, np.ndarray]:
        """Frame ``index`` of every camera; ``sizes`` maps camera -> (width, height)."""
        sizes = sizes or {}
        return {c: self.image(index, c, sizes.get(c)) for c in self.cameras}

    def mask(self, index: int, camera: str) -> np.ndarray | None:
        """Label mask (H, W) uint8 of frame ``index``, or None when not recorded."""
        rel = (self.frames[index].get("masks") or {}).get(camera)
        if rel is None:
            return None
        return read_image(safe_relpath(self.root, rel, self.path), grayscale=True)

    def truth(self, index: int) -> dict[str, Any] | None:
        return self.frames[index].get("truth")

    @classmethod
    def load(cls, folder: str | os.PathLike) -> Episode:
        """Read and validate ``folder/episode.json``."""
        root = Path(folder)
        path = root / "episode.json"
        meta = read_json(path)
        validate_episode(meta, path)
        return cls(root, meta)


def validate_episode(meta: Any, path: str | os.PathLike) -> None:
    """Raise InputError naming the field of ``episode.json`` that is wrong."""
    if not isinstance(meta, dict):
        raise InputError(path, "expected a JSON object")
    if meta.get("version") != EPISODE_VERSION:
        raise InputError(
            path,
            f"unsupported version {meta.get('version')!r} "
            f"(this taskverify reads version {EPISODE_VERSION})",
            "version",
        )
    for key in ("task", "instance", "split", "kind"):
        if not isinstance(meta.get(key), str):
            raise InputError(path, f"expected a string, got {meta.get(key)!r}", key)
    if meta["kind"] not in KINDS:
        raise InputError(path, f"expected one of {KINDS}, got {meta['kind']!r}", "kind")
    cams = meta.get("cameras")
    if not isinstance(cams, list) or not cams or not all(isinstance(c, str) for c in cams):
        raise InputError(path, "expected a non-empty list of camera names", "cameras")
    frames = meta.get("frames")
    if not isinstance(frames, list):
        raise InputError(path, "expected a list", "frames")
    for i, fr in enumerate(frames):
        where = f"frames[{i}]"
        if not isinstance(fr, dict):
            raise InputError(path, "expected an object", where)
        t = fr.get("time")
        if isinstance(t, bool) or not isinstance(t, int | float) or not np.isfinite(t):
            raise InputError(path, f"expected a finite number, got {t!r}", f"{where}.time")
        imgs = fr.get("images")
        if not isinstance(imgs, dict):
            raise InputError(path, "expected an object camera -> file", f"{where}.images")
        root = Path(path).parent
        for c in cams:
            if c not in imgs:
                raise InputError(path, "missing camera", f"{where}.images.{c}")
            safe_relpath(root, imgs[c], path)
        masks = fr.get("masks")
        if masks is not None:
            if not isinstance(masks, dict):
                raise InputError(path, "expected an object camera -> file", f"{where}.masks")
            for rel in masks.values():
                safe_relpath(root, rel, path)
        if fr.get("truth") is not None and not isinstance(fr["truth"], dict):
            raise InputError(path, "expected an object or null", f"{where}.truth")


class EpisodeWriter:
    """Writes an episode frame by frame; the manifest is written by :meth:`close`.

    Use as a context manager: on an exception the manifest is not written, so the episode
    stays unfinished and is redone by a resumed run.
    """

    def __init__(
        self,
        folder: str | os.PathLike,
        *,
        task: str,
        instance: str,
        split: str,
        kind: str,
        cameras: list[str],
        condition: str = "same",
        seed: int = 0,
        mask_labels: dict[str, int] | None = None,
        image_ext: str = ".png",
        extra: dict[str, Any] | None = None,
    ):
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        self.root = Path(folder)
        self.ext = image_ext
        self.meta: dict[str, Any] = {
            "version": EPISODE_VERSION,
            "task": task,
            "instance": instance,
            "split": split,
            "kind": kind,
            "condition": condition,
            "seed": int(seed),
            "cameras": list(cameras),
            "mask_labels": dict(mask_labels or {}),
            "frames": [],
            **(extra or {}),
        }

    def add_frame(
        self,
        time: float,
        images: dict[str, np.ndarray],
        masks: dict[str, np.ndarray] | None = None,
        truth: dict[str, Any] | None = None,
    ) -> int:
        """Write one frame's images (and masks) now; returns its index."""
        index = len(self.meta["frames"])
        frame: dict[str, Any] = {"index": index, "time": float(time), "images": {}}
        for cam in self.meta["cameras"]:
            rel = f"{cam}/{index:06d}{self.ext}"
            write_image(self.root / rel, images[cam])
            frame["images"][cam] = rel
        if masks:
            frame["masks"] = {}
            for cam, m in masks.items():
                rel = f"{cam}/{index:06d}_mask.png"
                write_image(self.root / rel, m)
                frame["masks"][cam] = rel
        if truth is not None:
            frame["truth"] = truth
        self.meta["frames"].append(frame)
        return index

    def close(self) -> Episode:
        path = self.root / "episode.json"
        write_json(path, self.meta)
        return Episode(self.root, self.meta)

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()


def find_episodes(folder: str | os.PathLike) -> list[Episode]:
    """All finished episodes under ``folder`` (sorted by path); unfinished ones skipped."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return [Episode.load(p.parent) for p in sorted(folder.glob("*/episode.json"))]
