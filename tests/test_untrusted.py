"""Untrusted files: nothing is unpickled, paths inside manifests stay inside their folder,
and images over the documented limits are refused from their header, before decoding."""

from __future__ import annotations

import json
import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from taskverify.dataset import Episode, read_coco, read_image, write_image
from taskverify.dataset import io as tvio
from taskverify.errors import InputError
from tests.untrained import write_tiny_episode, write_untrained_model

SRC = Path(__file__).resolve().parents[1] / "src" / "taskverify"


def _code_lines():
    for path in sorted(SRC.rglob("*.py")):
        for i, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            yield path.relative_to(SRC), i, code


def test_no_pickle_anywhere_in_the_package():
    bad = []
    for path, i, code in _code_lines():
        if re.search(r"\bimport pickle\b|\bpickle\.|\bcPickle\b|\bdill\b|\bjoblib\b", code):
            bad.append(f"{path}:{i}: {code.strip()}")
        if re.search(r"\btorch\.load\(", code) and "weights_only=True" not in code:
            bad.append(f"{path}:{i}: torch.load without weights_only=True")
        if re.search(r"\bnp\.load\(|\bnumpy\.load\(", code) and "allow_pickle=False" not in code:
            bad.append(f"{path}:{i}: np.load without allow_pickle=False")
        if re.search(r"allow_pickle\s*=\s*True|\byaml\.load\(|\bmarshal\.loads?\(", code):
            bad.append(f"{path}:{i}: {code.strip()}")
        if re.search(r"(?<![\w.])(eval|exec)\(", code):
            bad.append(f"{path}:{i}: {code.strip()}")
    assert bad == []


def test_checkpoints_are_safetensors_and_json_only(tmp_path):
    write_untrained_model(tmp_path / "model")
    suffixes = {p.suffix for p in (tmp_path / "model").rglob("*") if p.is_file()}
    assert suffixes <= {".safetensors", ".json", ".toml", ".npz"}, suffixes


# ------------------------------------------------------------------------------ paths
ESCAPES = ["../outside.png", "/etc/passwd", "a/../../b.png", "..", ""]


@pytest.mark.parametrize("rel", ESCAPES)
def test_episode_paths_stay_inside_the_episode(tmp_path, rel):
    ep = write_tiny_episode(tmp_path / "ws")
    doc = json.loads((ep / "episode.json").read_text())
    doc["frames"][0]["images"]["base"] = rel
    (ep / "episode.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="episode.json"):
        Episode.load(ep)


@pytest.mark.parametrize("what", ["frame", "camera folder"])
def test_a_frame_that_links_outside_the_episode_is_refused(tmp_path, what):
    ep = write_tiny_episode(tmp_path / "ws")
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    if what == "frame":
        frame = ep / json.loads((ep / "episode.json").read_text())["frames"][0]["images"]["base"]
        (outside / frame.name).write_bytes(frame.read_bytes())
        frame.unlink()
        frame.symlink_to(outside / frame.name)
    else:
        (ep / "base").rename(outside / "base")
        (ep / "base").symlink_to(outside / "base")
    with pytest.raises(InputError, match="outside"):
        Episode.load(ep)


def test_a_link_that_stays_inside_the_episode_is_followed(tmp_path):
    ep = write_tiny_episode(tmp_path / "ws")
    doc = json.loads((ep / "episode.json").read_text())
    frame = ep / doc["frames"][0]["images"]["base"]
    (ep / "alias.png").symlink_to(frame)
    doc["frames"][0]["images"]["base"] = "alias.png"
    (ep / "episode.json").write_text(json.dumps(doc))
    assert Episode.load(ep).image(0, "base").shape[2] == 3


@pytest.mark.parametrize("rel", ESCAPES)
def test_mask_paths_stay_inside_the_episode(tmp_path, rel):
    ep = write_tiny_episode(tmp_path / "ws")
    doc = json.loads((ep / "episode.json").read_text())
    doc["frames"][1]["masks"]["side"] = rel
    (ep / "episode.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="episode.json"):
        Episode.load(ep)


@pytest.mark.parametrize("rel", ESCAPES[:3])
def test_coco_image_paths_stay_inside_the_image_folder(tmp_path, rel):
    from taskverify.models import CocoSamples
    from taskverify.models.toy import write_toy_coco

    coco = write_toy_coco(tmp_path, 2, width=40, height=32, length_range=(8.0, 14.0))
    doc = json.loads(coco.read_text())
    doc["images"][1]["file_name"] = rel
    coco.write_text(json.dumps(doc))
    read_coco(coco)  # a string is a valid COCO file_name ...
    with pytest.raises(InputError, match="coco.json"):
        CocoSamples(coco)  # ... but taskverify reads images inside the image folder only


@pytest.mark.parametrize("rel", ESCAPES[:3])
def test_cutout_paths_stay_inside_the_workspace(tmp_path, rel):
    from taskverify.dataset import Workspace, write_json
    from taskverify.synth.sources import load_task_sources
    from taskverify.tasks import load_task

    ws = Workspace(tmp_path)
    ws.create(seed=0)
    ext = ws.extraction("insertion")
    frames = [
        {
            "index": 0,
            "phase": 0.0,
            "views": {
                "base": {
                    "object": {"x": 10.0, "y": 10.0, "theta": 0.0},
                    "target": {"x": 20.0, "y": 20.0, "theta": 0.0},
                }
            },
        }
    ]
    write_json(
        ext / "trajectories.json",
        {"demos": [{"instance": "red_square_peg", "frames": frames}], "cameras": ["base"]},
    )
    cut = {"role": "object", "camera": "base", "instance": "red_square_peg", "file": rel}
    write_json(ext / "cutouts.json", [cut | {"center": [1, 1], "theta": 0.0}])
    with pytest.raises(InputError, match="cutouts.json"):
        load_task_sources(ws, load_task("insertion"))


@pytest.mark.parametrize("name", ["../../etc/passwd", "/abs", "a/b", ".hidden", "x" * 80])
def test_model_manifest_task_names_cannot_point_elsewhere(tmp_path, name):
    from taskverify.status import TaskStatusEstimator

    write_untrained_model(tmp_path / "model")
    p = tmp_path / "model" / "estimator.json"
    doc = json.loads(p.read_text())
    doc["tasks"] = [name]
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"estimator.json: tasks\[0\]"):
        TaskStatusEstimator.load(tmp_path / "model")


# ------------------------------------------------------------------------------ images
def _png_header(w: int, h: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    return (
        b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + chunk + struct.pack(">I", zlib.crc32(chunk))
    )


def _jpeg_header(w: int, h: int) -> bytes:
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, h, w, 1) + b"\x01\x11\x00"
    return b"\xff\xd8" + sof + b"\xff\xd9"


def _bmp_header(w: int, h: int) -> bytes:
    dib = struct.pack("<IiiHHIIiiII", 40, w, h, 1, 24, 0, 0, 2835, 2835, 0, 0)
    return b"BM" + struct.pack("<IHHI", 54, 0, 0, 54) + dib


def _webp_header(w: int, h: int) -> bytes:
    vp8x = b"VP8X" + struct.pack("<I", 10) + b"\x00\x00\x00\x00"
    vp8x += (w - 1).to_bytes(3, "little") + (h - 1).to_bytes(3, "little")
    return b"RIFF" + struct.pack("<I", 4 + len(vp8x)) + b"WEBP" + vp8x


def _tiff_header(w: int, h: int) -> bytes:
    entries = struct.pack("<HHII", 256, 4, 1, w) + struct.pack("<HHII", 257, 4, 1, h)
    return b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", 2) + entries + b"\x00" * 4


HEADERS = {
    "png": _png_header,
    "jpg": _jpeg_header,
    "bmp": _bmp_header,
    "webp": _webp_header,
    "tiff": _tiff_header,
}


@pytest.mark.parametrize("fmt", sorted(HEADERS))
def test_huge_images_are_refused_before_decoding(tmp_path, monkeypatch, fmt):
    import cv2

    def no_decoding(*args, **kwargs):
        raise AssertionError("decoded an image over the size limit")

    monkeypatch.setattr(cv2, "imdecode", no_decoding)
    side = int(np.sqrt(tvio.MAX_IMAGE_PIXELS)) + 1
    p = tmp_path / f"bomb.{fmt}"
    p.write_bytes(HEADERS[fmt](side, side))
    with pytest.raises(InputError, match=rf"bomb.{fmt}: image is {side} x {side} pixels, over"):
        read_image(p)
    assert tvio._header_size(HEADERS[fmt](123, 45)) == (123, 45)  # the header is read right


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp", ".webp", ".tiff"])
def test_images_of_every_supported_format_read_back(tmp_path, ext):
    import cv2

    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (24, 30, 3), dtype=np.uint8)
    p = tmp_path / f"a{ext}"
    ok, buf = cv2.imencode(ext, img[..., ::-1])
    assert ok
    p.write_bytes(buf.tobytes())
    back = read_image(p, size=(30, 24))
    assert back.shape == (24, 30, 3)
    if ext in (".png", ".bmp", ".tiff"):
        np.testing.assert_array_equal(back, img)


@pytest.mark.parametrize("ext", [".png", ".bmp", ".webp"])
def test_truncated_images_are_refused(tmp_path, ext):
    import cv2

    img = np.random.default_rng(1).integers(0, 255, (40, 50, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(ext, img)
    assert ok
    data = buf.tobytes()
    p = tmp_path / f"cut{ext}"
    p.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(InputError, match=f"cut{ext}"):
        read_image(p)


def test_a_cut_jpeg_with_an_end_marker_appended_is_refused(tmp_path):
    import cv2

    rng = np.random.default_rng(2)
    img = cv2.GaussianBlur(rng.integers(0, 255, (160, 200, 3), dtype=np.uint8), (9, 9), 3)
    good = tmp_path / "good.jpg"
    write_image(good, img)
    data = good.read_bytes()
    cut = tmp_path / "cut.jpg"
    cut.write_bytes(data[: len(data) // 3] + b"\xff\xd9")  # looks complete at its end
    assert read_image(good).shape == (160, 200, 3)
    with pytest.raises(InputError, match="cut.jpg.*corrupt JPEG"):
        read_image(cut)


def test_an_integer_beyond_64_bits_is_refused(tmp_path):
    p = tmp_path / "big.json"
    p.write_text('{"time": 1' + "0" * 400 + "}")
    with pytest.raises(InputError, match="big.json.*out of range"):
        tvio.read_json(p)


def test_json_nested_too_deeply_is_refused(tmp_path):
    p = tmp_path / "deep.json"
    p.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(InputError, match="deep.json.*nested"):
        tvio.read_json(p)


def test_written_files_get_the_users_umask(tmp_path):
    import os

    tvio.write_json(tmp_path / "a.json", {"a": 1})
    write_image(tmp_path / "a.png", np.zeros((4, 4, 3), np.uint8))
    for name in ("a.json", "a.png"):
        assert (tmp_path / name).stat().st_mode & 0o777 == tvio.FILE_MODE, name
    assert tvio.FILE_MODE == 0o666 & ~tvio._umask()
    assert not os.access(tmp_path / "a.json", os.X_OK)


def test_other_formats_are_refused(tmp_path):
    p = tmp_path / "a.ppm"
    p.write_bytes(b"P6\n2 2\n255\n" + bytes(12))
    with pytest.raises(InputError, match="supported format"):
        read_image(p)


def test_a_file_over_the_byte_limit_is_refused_unread(tmp_path, monkeypatch):
    p = tmp_path / "big.png"
    write_image(p, np.zeros((8, 8, 3), np.uint8))
    monkeypatch.setattr(tvio, "MAX_IMAGE_BYTES", 10)
    with pytest.raises(InputError, match="over the 10 limit"):
        read_image(p)
