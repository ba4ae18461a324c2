"""Frames from a camera's files: one image, a folder of images, a video, or an image topic
of a ROS bag, and several cameras' frames paired frame by frame.

What ``taskverify assess --camera CAMERA=SOURCE`` and ``taskverify import`` read: the
frames of each camera in order, decoded and checked like every other image
(:func:`~taskverify.dataset.io.read_image`), videos through OpenCV's ``VideoCapture``, ROS
bags through :mod:`taskverify.dataset.rosbag`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

from taskverify.dataset.io import read_image
from taskverify.dataset.rosbag import TopicFrames, split_source
from taskverify.errors import InputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v")


class FrameSource:
    """The frames of one camera, in order.

    Parameters
    ----------
    path : path
        An image file (one frame), a folder of image files (sorted by name), a video
        file (by its suffix: ``VIDEO_SUFFIXES``), or ``BAG:/topic``: an image topic of a ROS 1
        bag, a ROS 2 bag folder or an MCAP file (:class:`~taskverify.dataset.rosbag.TopicFrames`).
    size : (width, height), optional
        The camera's calibrated size; a frame of another size is an InputError naming it.

    Raises
    ------
    InputError
        The path does not exist, a folder holds no image, a video does not open, or a bag's
        topic is missing, of another type or of an encoding not read.
    """

    def __init__(self, path: str | os.PathLike, size: tuple[int, int] | None = None):
        self.path = Path(path)
        self.size = size
        self.files: list[Path] | None = None
        self.topic: TopicFrames | None = None
        bag = split_source(path)
        if bag is not None:
            self.topic = TopicFrames(*bag, size=size)
            self.path = self.topic.path
        elif self.path.is_dir():
            self.files = sorted(
                p for p in self.path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
            )
            if not self.files:
                raise InputError(
                    self.path, f"no images ({', '.join(IMAGE_SUFFIXES)}) in the folder"
                )
        elif not self.path.is_file():
            raise InputError(self.path, "not found")
        elif self.path.suffix.lower() in VIDEO_SUFFIXES:
            self._check_video()
        else:
            self.files = [self.path]

    def _check_video(self) -> None:
        import cv2

        cap = cv2.VideoCapture(str(self.path))
        try:
            if not cap.isOpened():
                raise InputError(self.path, "not a video OpenCV can open")
        finally:
            cap.release()

    def __len__(self) -> int:
        """Frames in the source (for a video, as its container says; for a topic, as the
        bag's index says)."""
        if self.files is not None:
            return len(self.files)
        if self.topic is not None:
            return len(self.topic)
        import cv2

        cap = cv2.VideoCapture(str(self.path))
        try:
            return max(0, int(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
        finally:
            cap.release()

    def __iter__(self) -> Iterator[tuple[str, np.ndarray]]:
        """``(name, frame)``: the file path or ``VIDEO#index``, and the RGB frame
        (H, W, 3) uint8; for a topic ``BAG:TOPIC#index``."""
        if self.files is not None:
            for f in self.files:
                yield str(f), read_image(f, size=self.size)
            return
        if self.topic is not None:
            yield from self.topic
            return
        import cv2

        cap = cv2.VideoCapture(str(self.path))
        try:
            i = 0
            while True:
                ok, bgr = cap.read()
                if not ok:
                    return
                name = f"{self.path}#{i}"
                if self.size is not None and (bgr.shape[1], bgr.shape[0]) != tuple(self.size):
                    raise InputError(
                        name,
                        f"expected {self.size[0]} x {self.size[1]} pixels, "
                        f"got {bgr.shape[1]} x {bgr.shape[0]}",
                    )
                yield name, np.ascontiguousarray(bgr[..., ::-1])
                i += 1
        finally:
            cap.release()


def paired_frames(
    sources: Mapping[str, FrameSource], every: int = 1
) -> Iterator[tuple[int, dict[str, str], dict[str, np.ndarray]]]:
    """The cameras' frames paired by their order: ``(index, names, frames)`` with
    ``names`` and ``frames`` keyed by camera, every ``every``-th frame.

    Raises
    ------
    InputError
        The sources hold different numbers of frames (said before the first frame for
        folders, when one runs out for videos).
    """
    if every < 1:
        raise InputError("--every", f"must be at least 1, got {every}")
    counts = {c: len(s) for c, s in sources.items() if s.files is not None}
    if len(set(counts.values())) > 1:
        raise InputError(
            next(iter(sources.values())).path,
            "the cameras hold different numbers of frames: "
            + ", ".join(f"{c} {n}" for c, n in counts.items()),
        )
    iters = {c: iter(s) for c, s in sources.items()}
    index = 0
    while True:
        got = {c: next(it, None) for c, it in iters.items()}
        ended = [c for c, g in got.items() if g is None]
        if ended:
            if len(ended) != len(got):
                raise InputError(
                    sources[ended[0]].path,
                    f"camera {ended[0]!r} ran out of frames at frame {index}, the others did not",
                )
            return
        if index % every == 0:
            yield index, {c: g[0] for c, g in got.items()}, {c: g[1] for c, g in got.items()}
        index += 1
