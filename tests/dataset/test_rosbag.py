"""Cameras' frames from ROS recordings (``BAG:/topic``): ROS 2 bag folders, bare MCAP files
and ROS 1 bags that the tests write themselves with rosbags, read back pixel for pixel,
imported through the CLI, and bad bags refused in one line before anything is written."""

from __future__ import annotations

import numpy as np
import pytest

from taskverify.cli.main import main
from taskverify.dataset import Episode, Workspace, write_cameras
from taskverify.dataset.frames import FrameSource, paired_frames
from taskverify.errors import InputError
from taskverify.geometry import PinholeCamera
from tests.untrained import CAMS, H, W

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"


def _frames(n: int, seed: int) -> list[np.ndarray]:
    import cv2

    rng = np.random.default_rng(seed)
    # smooth, so that a JPEG of it stays close
    return [
        cv2.GaussianBlur(rng.integers(0, 255, (H, W, 3), np.uint8), (0, 0), 2) for _ in range(n)
    ]


def _raw(frame: np.ndarray, encoding: str, pad: int = 0) -> dict:
    """The fields of an Image message holding ``frame`` (RGB) in ``encoding``, each row
    followed by ``pad`` bytes."""
    pixels = {
        "rgb8": frame,
        "bgr8": frame[..., ::-1],
        "rgba8": np.dstack([frame, np.full((H, W), 255, np.uint8)]),
        "bgra8": np.dstack([frame[..., ::-1], np.zeros((H, W), np.uint8)]),
        "mono8": frame[..., :1],
        "16UC1": np.dstack([frame[..., :1], frame[..., :1]]),  # two bytes a pixel
    }[encoding]
    rows = pixels.reshape(H, -1)
    rows = np.hstack([rows, np.zeros((H, pad), np.uint8)])
    return {"encoding": encoding, "step": rows.shape[1], "data": rows.reshape(-1)}


def _compressed(frame: np.ndarray, fmt: str) -> dict:
    import cv2

    ok, buf = cv2.imencode(f".{fmt}", np.ascontiguousarray(frame[..., ::-1]))
    assert ok
    return {"format": fmt, "data": buf.reshape(-1)}


def write_bag(path, streams: dict[str, list[dict]], how: str = "ros2") -> None:
    """A recording at ``path`` with one topic per ``streams`` item (its messages' fields:
    ``_raw`` for an Image, ``_compressed`` for a CompressedImage, ``{"text": ...}`` for a
    std_msgs String), message i of every topic at 0.1 s * i. ``how``: ``ros2`` (a sqlite3
    bag folder), ``mcap`` (an MCAP bag folder) or ``ros1`` (a .bag file)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    ros1 = how == "ros1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    if ros1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if how == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        for k, (topic, msgs) in enumerate(streams.items()):
            kinds = {
                IMAGE if "encoding" in m else COMPRESSED if "format" in m else "" for m in msgs
            }
            msgtype = kinds.pop() if len(kinds) == 1 and "" not in kinds else "std_msgs/msg/String"
            conn = writer.add_connection(topic, msgtype, typestore=ts)
            for i, fields in enumerate(msgs):
                t = 100_000_000 * i + 1000 * k
                stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
                head = {"seq": i} if ros1 else {}
                header = T["std_msgs/msg/Header"](**head, stamp=stamp, frame_id=topic)
                if msgtype == IMAGE:
                    msg = T[IMAGE](header=header, height=H, width=W, is_bigendian=0, **fields)
                elif msgtype == COMPRESSED:
                    msg = T[COMPRESSED](header=header, **fields)
                else:
                    msg = T[msgtype](data=fields["text"])
                raw = ts.serialize_ros1(msg, msgtype) if ros1 else ts.serialize_cdr(msg, msgtype)
                writer.write(conn, t, raw)


def test_image_and_compressed_topics_give_their_exact_pixels(tmp_path):
    frames = _frames(4, seed=1)
    encodings = [("rgb8", 0), ("bgr8", 4), ("rgba8", 0), ("bgra8", 2)]
    write_bag(
        tmp_path / "run",
        {
            "/base/image_raw": [
                _raw(f, e, pad) for f, (e, pad) in zip(frames, encodings, strict=True)
            ],
            "/side/image_raw/compressed": [_compressed(f, "png") for f in frames[::-1]],
            "/top/mono": [_raw(f, "mono8", pad=3) for f in frames],
            "/chatter": [{"text": "hello"}],
        },
    )
    base = FrameSource(f"{tmp_path / 'run'}:/base/image_raw", (W, H))
    side = FrameSource(f"{tmp_path / 'run'}:/side/image_raw/compressed", (W, H))
    mono = FrameSource(f"{tmp_path / 'run'}:/top/mono")
    assert len(base) == len(side) == len(mono) == 4
    got = list(paired_frames({"base": base, "side": side, "top": mono}))
    assert [i for i, _, _ in got] == [0, 1, 2, 3]
    for i, names, images in got:
        assert names["base"] == f"{tmp_path / 'run'}:/base/image_raw#{i}"
        np.testing.assert_array_equal(images["base"], frames[i])
        np.testing.assert_array_equal(images["side"], frames[3 - i])  # PNG: exact
        np.testing.assert_array_equal(images["top"], np.repeat(frames[i][..., :1], 3, axis=2))
        assert all(im.dtype == np.uint8 and im.shape == (H, W, 3) for im in images.values())


@pytest.mark.parametrize("how", ["ros1", "mcap_folder", "mcap_file"])
def test_ros1_bags_and_mcap_files_are_read_too(tmp_path, how):
    frames = _frames(3, seed=2)
    streams = {
        "/cam/image": [_raw(f, "bgr8") for f in frames],
        "/cam/jpeg": [_compressed(f, "jpeg") for f in frames],
    }
    if how == "ros1":
        bag = tmp_path / "run.bag"
        write_bag(bag, streams, "ros1")
    else:
        write_bag(tmp_path / "run", streams, "mcap")
        bag = tmp_path / "run"
        if how == "mcap_file":  # the bag's one file on its own, without metadata.yaml
            bag = (tmp_path / "run" / "run.mcap").rename(tmp_path / "alone.mcap")
    raw = [f for _, f in FrameSource(f"{bag}:/cam/image", (W, H))]
    jpeg = [f for _, f in FrameSource(f"{bag}:/cam/jpeg", (W, H))]
    assert len(raw) == len(jpeg) == 3
    for i, f in enumerate(frames):
        np.testing.assert_array_equal(raw[i], f)
        assert np.abs(jpeg[i].astype(int) - f).mean() < 6  # JPEG: close


@pytest.fixture
def bag_ws(tmp_path):
    """A workspace with the calibration of two cameras, and a ROS 2 bag of both (base as
    raw images, side as PNGs) plus a topic of another type and one of 16-bit depth."""
    frames = _frames(5, seed=3)
    write_bag(
        tmp_path / "run",
        {
            "/base/image_raw": [_raw(f, "rgb8") for f in frames],
            "/side/compressed": [_compressed(f, "png") for f in frames],
            "/chatter": [{"text": "hello"}],
            "/depth": [_raw(f, "16UC1") for f in frames],
        },
    )
    write_cameras(Workspace(tmp_path / "ws").cameras_json("insertion"), CAMS)
    return tmp_path, frames


def _import(tmp_path, base: str, side: str = "/side/compressed"):
    argv = ["import", str(tmp_path / "ws"), "--task", "insertion", "--kind", "demo"]
    argv += ["--instance", "red_square_peg", "--name", "ep-00"]
    argv += ["--camera", f"base={base}", "--camera", f"side={tmp_path / 'run'}:{side}"]
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_two_topics_of_one_bag_become_an_episode(bag_ws, capsys):
    tmp_path, frames = bag_ws
    assert _import(tmp_path, f"{tmp_path / 'run'}:/base/image_raw") == 0
    assert "5 frames" in capsys.readouterr().out
    ep = Episode.load(tmp_path / "ws/recordings/insertion/demo/ep-00")
    assert len(ep) == 5 and ep.cameras == ["base", "side"]
    for i in (0, 4):
        np.testing.assert_array_equal(ep.image(i, "base"), frames[i])
        np.testing.assert_array_equal(ep.image(i, "side"), frames[i])


def _tree(root):
    return sorted((str(p.relative_to(root)), p.stat().st_size) for p in root.rglob("*"))


@pytest.mark.parametrize(
    "what, expect",
    [
        ("missing_topic", "its image topics: /base/image_raw, /depth, /side/compressed"),
        ("no_topic", "name the topic"),
        ("other_type", "std_msgs/msg/String"),
        ("encoding", "'16UC1'"),
        ("corrupt", "not a ROS bag"),
        ("missing_bag", "not found"),
        ("wrong_size", f"expected {2 * W} x {2 * H} pixels"),
    ],
)
def test_bad_bags_are_refused_in_one_line_before_anything_is_written(bag_ws, capsys, what, expect):
    tmp_path, _ = bag_ws
    bag = tmp_path / "run"
    base = {
        "missing_topic": f"{bag}:/base/image",
        "no_topic": f"{bag}",
        "other_type": f"{bag}:/chatter",
        "encoding": f"{bag}:/depth",
        "corrupt": f"{tmp_path / 'broken.bag'}:/base/image_raw",
        "missing_bag": f"{tmp_path / 'nowhere.mcap'}:/base/image_raw",
        "wrong_size": f"{bag}:/base/image_raw",
    }[what]
    if what == "corrupt":
        (tmp_path / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 8)
    if what == "wrong_size":  # calibrated at twice the bag's size
        twice = PinholeCamera.look_at("base", [1, 0, 1], [0, 0, 0], width=2 * W, height=2 * H)
        write_cameras(tmp_path / "ws/recordings/insertion/cameras.json", {**CAMS, "base": twice})
    before = _tree(tmp_path / "ws")
    assert _import(tmp_path, base) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert expect in err[0]
    assert base.split(":/")[0] in err[0]  # names the bag
    assert _tree(tmp_path / "ws") == before


def test_a_damaged_message_is_an_input_error_naming_it(tmp_path):
    frames = _frames(2, seed=5)
    short = _raw(frames[1], "rgb8")
    short["data"] = short["data"][:-W]  # a row short
    write_bag(tmp_path / "run", {"/cam": [_raw(frames[0], "rgb8"), short]})
    src = FrameSource(f"{tmp_path / 'run'}:/cam")
    with pytest.raises(InputError, match=r"/cam#1: .* needs \d+ bytes"):
        list(src)


def test_assess_streams_two_topics_of_a_bag(tmp_path, capsys):
    import json

    from tests.untrained import write_untrained_model

    write_untrained_model(tmp_path / "model")
    frames = _frames(2, seed=6)
    write_bag(
        tmp_path / "run.bag",
        {
            "/base": [_raw(f, "bgr8") for f in frames],
            "/side": [_compressed(f, "png") for f in frames],
        },
        "ros1",
    )
    out = tmp_path / "status.jsonl"
    argv = ["assess", str(tmp_path / "model"), "--out", str(out)]
    argv += ["--camera", f"base={tmp_path / 'run.bag'}:/base"]
    argv += ["--camera", f"side={tmp_path / 'run.bag'}:/side"]
    assert main(argv) == 0
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert [d["frame"] for d in lines] == [0, 1]
    assert lines[1]["images"]["side"] == f"{tmp_path / 'run.bag'}:/side#1"
