import json
import os

import numpy as np
import pytest

from taskverify.dataset import (
    atomic_path,
    read_image,
    read_json,
    safe_relpath,
    write_image,
    write_json,
)
from taskverify.errors import InputError


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.json"
    write_json(target, {"a": 1})
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert read_json(target) == {"a": 1}  # the old file is intact
    assert os.listdir(tmp_path) == ["out.json"]  # no temporary left behind


def test_json_refuses_nan(tmp_path):
    with pytest.raises(ValueError):
        write_json(tmp_path / "x.json", {"a": float("nan")})
    (tmp_path / "y.json").write_text('{"a": NaN}')
    with pytest.raises(InputError, match="y.json: NaN is not valid JSON"):
        read_json(tmp_path / "y.json")


def test_truncated_json_named(tmp_path):
    p = tmp_path / "ann.json"
    p.write_text(json.dumps({"images": [1, 2, 3]})[:-5])
    with pytest.raises(InputError, match=r"ann.json: truncated JSON"):
        read_json(p)
    with pytest.raises(InputError, match="file not found"):
        read_json(tmp_path / "missing.json")


@pytest.mark.parametrize("ext", [".png", ".jpg"])
def test_image_round_trip_and_truncation(tmp_path, ext):
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (32, 40, 3), dtype=np.uint8)
    p = tmp_path / f"a{ext}"
    write_image(p, img)
    back = read_image(p, size=(40, 32))
    assert back.shape == img.shape
    if ext == ".png":
        np.testing.assert_array_equal(back, img)
        assert back[0, 0, 0] == img[0, 0, 0]  # RGB order kept
    with pytest.raises(InputError, match="expected 41 x 32"):
        read_image(p, size=(41, 32))
    data = p.read_bytes()
    cut = tmp_path / f"cut{ext}"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"cut\.(png|jpg): .*(truncated|corrupt)"):
        read_image(cut)
    junk = tmp_path / f"junk{ext}"
    junk.write_bytes(b"not an image at all")
    with pytest.raises(InputError, match="junk"):
        read_image(junk)


def test_huge_image_refused_before_decoding(tmp_path):
    import struct
    import zlib

    # A valid PNG header claiming 100000 x 100000 pixels (the data is never decoded).
    ihdr = struct.pack(">IIBBBBB", 100000, 100000, 8, 2, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    png = (
        b"\x89PNG\r\n\x1a\n"
        + struct.pack(">I", len(ihdr))
        + chunk
        + struct.pack(">I", zlib.crc32(chunk))
    )
    p = tmp_path / "bomb.png"
    p.write_bytes(png)
    with pytest.raises(InputError, match="over the"):
        read_image(p)


def test_safe_relpath(tmp_path):
    assert safe_relpath(tmp_path, "a/b.png", "m.json") == tmp_path / "a" / "b.png"
    for bad in ("../x.png", "/etc/passwd", "a/../../x"):
        with pytest.raises(InputError, match="inside"):
            safe_relpath(tmp_path, bad, "m.json")
