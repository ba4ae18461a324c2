"""Demonstration frames as training images: boxes from tracked poses, the COCO entries."""

import json

import numpy as np
import pytest

from taskverify.synth import generate_dataset
from taskverify.synth.compose import Cutout
from taskverify.synth.generator import Sample
from taskverify.synth.real import pose_box
from taskverify.synth.toy import toy_sources
from taskverify.tasks import category_names


def rect_cutout(w=10, h=20, theta=0.0, scale=1.0):
    rgba = np.zeros((h + 4, w + 4, 4), np.uint8)
    rgba[2 : 2 + h, 2 : 2 + w] = 200
    return Cutout(rgba, ((w + 3) / 2, (h + 3) / 2), theta, scale=scale)


def test_pose_box_follows_the_tracked_pose():
    cut = rect_cutout()
    box = pose_box(cut, 100.0, 80.0, 0.0, 1.0, (400, 320))
    assert box == pytest.approx([95.0, 70.0, 105.0, 90.0], abs=0.6)
    # A quarter turn swaps the sides; twice the scale doubles them.
    x0, y0, x1, y1 = pose_box(cut, 100.0, 80.0, np.pi / 2, 2.0, (400, 320))
    assert (x1 - x0, y1 - y0) == pytest.approx((40.0, 20.0), abs=1.5)
    assert ((x0 + x1) / 2, (y0 + y1) / 2) == pytest.approx((100.0, 80.0), abs=1.0)
    # The cut-out's own angle and scale are undone first.
    turned = rect_cutout(theta=np.pi / 2, scale=2.0)
    x0, y0, x1, y1 = pose_box(turned, 100.0, 80.0, np.pi / 2, 2.0, (400, 320))
    assert (x1 - x0, y1 - y0) == pytest.approx((10.0, 20.0), abs=1.0)


def test_pose_box_is_clipped_and_none_outside():
    cut = rect_cutout()
    x0, _, x1, _ = pose_box(cut, 2.0, 80.0, 0.0, 1.0, (400, 320))
    assert x0 == 0.0 and x1 == pytest.approx(7.0, abs=0.6)
    assert pose_box(cut, -50.0, 80.0, 0.0, 1.0, (400, 320)) is None


def test_demonstration_frames_are_written_with_their_source(tmp_path):
    from pycocotools.coco import COCO

    from taskverify.config import SynthConfig
    from taskverify.synth import SynthGenerator

    src = toy_sources()
    gen = SynthGenerator([src], category_names([src.spec]), SynthConfig(), seed=0)
    image = np.full((320, 400, 3), 90, np.uint8)
    label = {
        "category_id": 1,
        "role": "object",
        "task": src.spec.name,
        "instance": "a",
        "phase": 0.2,
        "box": [10.0, 20.0, 40.0, 60.0],
        "center": [25.0, 40.0],
        "theta": 0.5,
        "visible_fraction": None,
        "camera": "base",
    }
    extra = [("demo_000000.jpg", Sample(image, [label]))]
    stats = generate_dataset(gen, tmp_path, count=4, workers=1, extra=extra)
    assert stats["images"] == 5 and stats["demonstration_images"] == 1
    coco = COCO(str(tmp_path / "annotations.json"))
    doc = json.loads((tmp_path / "annotations.json").read_text())
    demo = [im for im in doc["images"] if im["source"] == "demonstration"]
    assert [im["file_name"] for im in demo] == ["images/demo_000000.jpg"]
    ann = coco.loadAnns(coco.getAnnIds(imgIds=[demo[0]["id"]]))[0]
    assert ann["bbox"] == pytest.approx([10.0, 20.0, 30.0, 40.0])
    assert ann["center"] == [25.0, 40.0] and ann["phase"] == 0.2
    assert (tmp_path / "images" / "demo_000000.jpg").is_file()
