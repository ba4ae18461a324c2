"""A camera's frames from one image topic of a ROS recording: a ROS 1 bag (``.bag``), a
ROS 2 bag folder (``metadata.yaml`` beside its sqlite3 or MCAP files) or one ``.mcap``
file, named as ``PATH:/topic``.

The recordings are read with the `rosbags <https://gitlab.com/ternaris/rosbags>`_
package, which is pure Python and brings its own message definitions, so that a bag is
read where ROS is not installed (a laptop, a CI runner) and taskverify depends on no ROS
distribution. The messages of the topic are read in the order of the bag (the time they
were recorded) and turned into RGB uint8 (H, W, 3) frames: ``sensor_msgs/msg/Image`` in
the 8-bit encodings of ``ENCODINGS``, ``sensor_msgs/msg/CompressedImage`` as JPEG or PNG,
decoded with the checks of every other image (:func:`~taskverify.dataset.io.decode_image`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path

import numpy as np

from taskverify.dataset.io import decode_image, error_line
from taskverify.errors import InputError

BAG_SUFFIXES = (".bag", ".mcap")
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
# encoding -> (channels, the channels of RGB in the message's order)
ENCODINGS = {
    "rgb8": (3, [0, 1, 2]),
    "bgr8": (3, [2, 1, 0]),
    "rgba8": (4, [0, 1, 2]),
    "bgra8": (4, [2, 1, 0]),
    "mono8": (1, [0, 0, 0]),
}


def is_bag(path: Path) -> bool:
    """Whether ``path`` names a ROS recording: a ``.bag`` or ``.mcap`` file (existing or
    not, so that a missing one is said to be missing) or a folder with ``metadata.yaml``."""
    return path.suffix.lower() in BAG_SUFFIXES or (path / "metadata.yaml").is_file()


def split_source(source: str | os.PathLike) -> tuple[Path, str | None] | None:
    """``"run.bag:/cam/image"`` -> ``(Path("run.bag"), "/cam/image")``; a bag without a
    topic -> ``(bag, None)``; anything else (an image, a folder of images, a video) -> None.

    The topic is what follows the last ``:/`` (ROS names hold no colon), so that a path with
    a colon elsewhere (a Windows drive) still splits where the topic begins.
    """
    text = os.fspath(source)
    cut = text.rfind(":/")
    if cut > 0 and is_bag(Path(text[:cut])):
        return Path(text[:cut]), text[cut + 1 :]
    if is_bag(Path(text)):
        return Path(text), None
    return None


class TopicFrames:
    """The frames of one image topic of a ROS recording, in the bag's order.

    The bag is opened, the topic's type checked and its first frame decoded here, so that
    a missing topic, a topic of another type, a bag that does not open or an encoding that
    is not read is an InputError before anything is written.

    Parameters
    ----------
    bag : path
        A ``.bag`` file, a ROS 2 bag folder or a ``.mcap`` file.
    topic : str or None
        The topic, e.g. ``/camera/image_raw``; None is an InputError listing the bag's
        image topics.
    size : (width, height), optional
        The camera's calibrated size; a frame of another size is an InputError naming it.

    Raises
    ------
    InputError
        Any of the above, naming the bag and the topic.
    """

    def __init__(self, bag: str | os.PathLike, topic: str | None, size=None):
        self.path = Path(bag)
        self.topic = topic
        self.size = size
        self.name = f"{self.path}:{topic}"
        if not self.path.exists():
            raise InputError(self.path, "ROS bag not found")
        with closing(self._reader()) as reader:
            topics = {t: info.msgtype for t, info in reader.topics.items()}
            images = sorted(t for t, m in topics.items() if m in (IMAGE, COMPRESSED))
            listed = ", ".join(images) or "none"
            if topic is None:
                raise InputError(
                    self.path, f"name the topic as {self.path}:/TOPIC; its image topics: {listed}"
                )
            if topic not in topics:
                raise InputError(
                    self.path, f"no topic {topic!r} in the bag; its image topics: {listed}"
                )
            if topics[topic] not in (IMAGE, COMPRESSED):
                raise InputError(self.name, f"a {topics[topic]} topic, not {IMAGE} or {COMPRESSED}")
            self.count = reader.topics[topic].msgcount
            if self.count == 0:
                raise InputError(self.name, "the topic holds no messages")
            with closing(self._frames(reader)) as frames:
                next(frames)  # the first frame: its encoding and size

    def _reader(self):
        """The bag opened with rosbags; a bag it cannot open is an InputError."""
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        try:
            # the default types serve ROS 2 bags that carry no message definitions
            reader = AnyReader([self.path], default_typestore=get_typestore(Stores.LATEST))
            reader.open()
        except Exception as exc:  # rosbags raises many kinds on a damaged file
            raise InputError(
                self.path, f"not a ROS bag rosbags can read ({error_line(exc)})"
            ) from exc
        return reader

    def __len__(self) -> int:
        """The topic's messages, as the bag's index says."""
        return self.count

    def __iter__(self) -> Iterator[tuple[str, np.ndarray]]:
        """``(name, frame)``: ``BAG:TOPIC#index`` and the RGB frame (H, W, 3) uint8."""
        with closing(self._reader()) as reader:
            yield from self._frames(reader)

    def _frames(self, reader) -> Iterator[tuple[str, np.ndarray]]:
        conns = [c for c in reader.connections if c.topic == self.topic]
        messages = reader.messages(connections=conns)
        index = 0
        while True:
            name = f"{self.name}#{index}"
            try:
                got = next(messages, None)
                if got is None:
                    return
                conn, _, raw = got
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # a damaged chunk or message, whatever rosbags says
                raise InputError(name, f"unreadable message ({error_line(exc)})") from exc
            if conn.msgtype == COMPRESSED:
                frame = _compressed(msg, name, self.size)
            else:
                frame = _raw(msg, name)
                if self.size is not None and (frame.shape[1], frame.shape[0]) != tuple(self.size):
                    raise InputError(
                        name,
                        f"expected {self.size[0]} x {self.size[1]} pixels, "
                        f"got {frame.shape[1]} x {frame.shape[0]}",
                    )
            yield name, frame
            index += 1


def _raw(msg, name: str) -> np.ndarray:
    """A ``sensor_msgs/msg/Image`` as RGB (H, W, 3) uint8."""
    encoding = str(msg.encoding)
    if encoding not in ENCODINGS:
        raise InputError(
            name, f"image encoding {encoding!r} is not read (only {', '.join(ENCODINGS)})"
        )
    channels, order = ENCODINGS[encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if h <= 0 or w <= 0 or step < w * channels or data.size < step * h:
        raise InputError(
            name,
            f"{w} x {h} {encoding} image with a row step of {step} bytes needs "
            f"{step * h} bytes, the message holds {data.size}",
        )
    pixels = data[: step * h].reshape(h, step)[:, : w * channels].reshape(h, w, channels)
    return np.ascontiguousarray(pixels[..., order])


def _compressed(msg, name: str, size) -> np.ndarray:
    """A ``sensor_msgs/msg/CompressedImage`` (JPEG or PNG) as RGB (H, W, 3) uint8."""
    fmt = str(msg.format)
    if "compressedDepth" in fmt:
        raise InputError(name, f"compressed image format {fmt!r} (depth) is not read")
    data = np.asarray(msg.data, dtype=np.uint8).tobytes()
    return decode_image(data, name, size=size)
