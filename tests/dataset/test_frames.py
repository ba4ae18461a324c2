"""Frame sources (an image, a folder, a video) and the cameras' frames paired."""

from __future__ import annotations

import numpy as np
import pytest

from taskverify.dataset import write_image
from taskverify.dataset.frames import FrameSource, paired_frames
from taskverify.errors import InputError


def _folder(path, n, w=40, h=32, seed=0):
    rng = np.random.default_rng(seed)
    frames = [rng.integers(0, 255, (h, w, 3), np.uint8) for _ in range(n)]
    for i, f in enumerate(frames):
        write_image(path / f"{i:03d}.png", f)
    return frames


def _video(path, n, w=40, h=32):
    import cv2

    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    assert out.isOpened()
    for i in range(n):
        out.write(np.full((h, w, 3), 20 * i, np.uint8))
    out.release()


def test_a_folder_is_read_in_name_order_and_paired_with_a_video(tmp_path):
    frames = _folder(tmp_path / "base", 4)
    _video(tmp_path / "side.avi", 4)
    src = {
        "base": FrameSource(tmp_path / "base", (40, 32)),
        "side": FrameSource(tmp_path / "side.avi"),
    }
    got = list(paired_frames(src))
    assert [i for i, _, _ in got] == [0, 1, 2, 3]
    np.testing.assert_array_equal(got[2][2]["base"], frames[2])
    assert got[2][1]["side"].endswith("side.avi#2")
    assert got[3][2]["side"].shape == (32, 40, 3)
    assert [i for i, _, _ in paired_frames(src, every=2)] == [0, 2]


def test_one_image_is_one_frame(tmp_path):
    _folder(tmp_path, 1)
    assert len(FrameSource(tmp_path / "000.png")) == 1


def test_sources_of_different_lengths_are_refused(tmp_path):
    _folder(tmp_path / "a", 3)
    _folder(tmp_path / "b", 2)
    src = {"base": FrameSource(tmp_path / "a"), "side": FrameSource(tmp_path / "b")}
    with pytest.raises(InputError, match="different numbers of frames: base 3, side 2"):
        next(paired_frames(src))
    _video(tmp_path / "v.avi", 2)
    src = {"base": FrameSource(tmp_path / "a"), "side": FrameSource(tmp_path / "v.avi")}
    with pytest.raises(InputError, match="'side' ran out of frames at frame 2"):
        list(paired_frames(src))


def test_bad_sources_are_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no images"):
        FrameSource(tmp_path / "empty")
    with pytest.raises(InputError, match="not found"):
        FrameSource(tmp_path / "nowhere.png")
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    with pytest.raises(InputError, match="bad.mp4: not a video"):
        FrameSource(tmp_path / "bad.mp4")
    _folder(tmp_path / "big", 1, w=50)
    with pytest.raises(InputError, match="expected 40 x 32"):
        list(FrameSource(tmp_path / "big", (40, 32)))
