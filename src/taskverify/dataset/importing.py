"""Episodes from your own cameras' files: each camera's frames (a folder of images or a
video, :mod:`taskverify.dataset.frames`) paired frame by frame and written into a
workspace in the format every stage reads, without ground truth.

The workspace's ``recordings/<task>/cameras.json`` (your calibration, e.g. from
``taskverify calibrate``) must be there first: every frame is checked against its camera's
size, and undistorted where the calibration has lens distortion
(:class:`~taskverify.dataset.undistort.Undistorter`), so that the workspace holds
pinhole images only. An episode already imported (its
``episode.json`` is written last) is left as it is, so a re-run after an interruption
imports only what is missing.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from taskverify.dataset.cameras import read_cameras
from taskverify.dataset.episode import EpisodeWriter
from taskverify.dataset.frames import FrameSource, paired_frames
from taskverify.dataset.undistort import Undistorter
from taskverify.dataset.workspace import Workspace
from taskverify.errors import InputError
from taskverify.tasks import TaskSpec

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")


@dataclass
class ImportSummary:
    folder: Path
    frames: int
    skipped: bool


def import_episode(
    ws: Workspace,
    spec: TaskSpec,
    kind: str,
    instance: str,
    sources: Mapping[str, str],
    name: str,
    *,
    every: int = 1,
    start: int = 0,
    stop: int | None = None,
    fps: float = 10.0,
    progress: bool = False,
) -> ImportSummary:
    """Import one episode.

    Parameters
    ----------
    ws : Workspace
        Created if missing.
    spec : TaskSpec
    kind : ``"demo"``, ``"success"`` or ``"eval"``
    instance : str
        An instance of ``spec``; its split is the episode's.
    sources : mapping camera -> path
        A folder of images or a video per camera of ``cameras.json``.
    name : str
        The episode's folder name (a plain word).
    every, start, stop : int
        Take every ``every``-th frame of frames ``start`` to ``stop`` (exclusive; all
        when None), counted in the sources.
    fps : float
        Frames per second of the sources: the episode's times are ``index / fps``.

    Raises
    ------
    InputError
        Before anything is written: no ``cameras.json``, a camera it lacks or one it has
        that is not given, an unknown instance, a bad name or range, a source that does not
        open. While importing, a frame of another size or sources of different lengths
        (the episode then stays unfinished: no ``episode.json``).
    """
    if kind not in ("demo", "success", "eval"):
        raise InputError("--kind", f"expected demo, success or eval, got {kind!r}")
    if not NAME.fullmatch(name):
        raise InputError("--name", f"expected a plain name (letters, digits, _ . -), got {name!r}")
    names = [i.name for i in spec.instances]
    if instance not in names:
        raise InputError("--instance", f"unknown instance {instance!r}; the task has {names}")
    if not (fps > 0 and fps < 1e6):
        raise InputError("--fps", f"must be a positive number, got {fps}")
    if start < 0 or (stop is not None and stop <= start) or every < 1:
        raise InputError("--start", f"no frames in {start}:{stop} every {every}")
    cams_path = ws.cameras_json(spec.name)
    if not cams_path.is_file():
        raise InputError(cams_path, "missing: write your cameras' calibration here first")
    cams = read_cameras(cams_path)
    if set(sources) != set(cams):
        raise InputError(
            "--camera",
            f"give one source for each camera of {cams_path.name}: {sorted(cams)} "
            f"(got {sorted(sources)})",
        )
    opened = {c: FrameSource(p, (cams[c].width, cams[c].height)) for c, p in sources.items()}
    undistort = {c: Undistorter(cam) for c, cam in cams.items()}
    folder = ws.episodes_dir(spec.name, kind) / name
    if (folder / "episode.json").is_file():
        return ImportSummary(folder, 0, True)
    ws.keep_spec(spec)  # refuses a spec that differs from the kept copy, before writing
    ws.root.mkdir(parents=True, exist_ok=True)
    if not ws.manifest_path.exists():
        ws.create(seed=0)
    split = spec.instance(instance).split
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(desc=f"import {name}", unit="frame")
    n = 0
    try:
        with EpisodeWriter(
            folder,
            task=spec.name,
            instance=instance,
            split=split,
            kind=kind,
            cameras=sorted(cams),
            image_ext=".png",
            mask_labels={"object": 1, "target": 2},
            extra={
                "source": {c: str(Path(p).resolve()) for c, p in sources.items()},
                "undistorted": sorted(c for c, cam in cams.items() if cam.distortion),
            },
        ) as w:
            for index, _, frames in paired_frames(opened):
                if stop is not None and index >= stop:
                    break
                if index < start or (index - start) % every:
                    continue
                w.add_frame(index / fps, {c: undistort[c](f) for c, f in frames.items()})
                n += 1
                if bar:
                    bar.update(1)
            if n == 0:
                raise InputError(
                    next(iter(opened.values())).path, f"no frames in {start}:{stop} every {every}"
                )
    finally:
        if bar:
            bar.close()
    return ImportSummary(folder, n, False)
