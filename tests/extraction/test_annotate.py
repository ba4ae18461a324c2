"""``taskverify annotate``: the model view's label mask from boxes (GrabCut) or mask files,
written where extraction reads it, with a preview; bad input refused before writing."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from taskverify.cli.main import main
from taskverify.dataset import Episode, EpisodeWriter, write_image
from taskverify.extraction.labels import label_masks
from tests.extraction.synthetic import ASYMMETRIC, RECTANGLE, background, draw_part


@pytest.fixture
def episode(tmp_path):
    """One frame of two cameras: an object and a target drawn at known places, no masks."""
    rng = np.random.default_rng(4)
    truth = {}
    with EpisodeWriter(
        tmp_path / "ep", task="insertion", instance="red_square_peg", split="learned",
        kind="demo", cameras=["base", "side"], image_ext=".png",
    ) as w:  # fmt: skip
        images = {}
        for cam, (ox, tx) in {"base": (120, 260), "side": (140, 250)}.items():
            img = background(rng, clutter=0)
            t = draw_part(img, RECTANGLE, (tx, 200, 0.0, 1.0), color=(40, 60, 200), patch=False)
            o = draw_part(img, ASYMMETRIC, (ox, 120, 0.3, 1.0))
            images[cam], truth[cam] = img, {"object": o, "target": t & ~o}
        w.add_frame(0.0, images)
    return tmp_path / "ep", truth


def _box(mask, pad=6):
    ys, xs = np.nonzero(mask)
    return f"{xs.min() - pad},{ys.min() - pad},{xs.max() + pad},{ys.max() + pad}"


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


def test_boxes_give_the_masks_extraction_reads(episode, capsys):
    ep_dir, truth = episode
    for cam, parts in truth.items():
        argv = ["annotate", str(ep_dir), "--camera", cam]
        assert (
            main([*argv, "--object", _box(parts["object"]), "--target", _box(parts["target"])]) == 0
        )
    assert "preview" in capsys.readouterr().out
    ep = Episode.load(ep_dir)
    for cam, parts in truth.items():
        got = label_masks(ep, cam)  # as extraction reads it
        for role in ("object", "target"):
            assert _iou(got[role], parts[role]) > 0.8, (cam, role)
        assert (ep_dir / cam / "000000_annotation.png").is_file()


def test_a_mask_file_is_taken_as_it_is(episode, tmp_path):
    ep_dir, truth = episode
    m = tmp_path / "object.png"
    write_image(m, truth["base"]["object"].astype(np.uint8) * 255)
    assert main(["annotate", str(ep_dir), "--camera", "base", "--object", str(m)]) == 0
    got = label_masks(Episode.load(ep_dir), "base")
    np.testing.assert_array_equal(got["object"], truth["base"]["object"])
    assert not got["target"].any()


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--camera", "top", "--object", "1,1,30,30"], "--camera"),
        (["--camera", "base"], "--object"),
        (["--camera", "base", "--object", "1,1,2"], "1,1,2"),
        (["--camera", "base", "--object", "390,300,500,400"], "--object"),
        (["--camera", "base", "--object", "1,1,30,30", "--frame", "3"], "--frame"),
        (["--camera", "base", "--target", "nowhere.png"], "nowhere.png"),
    ],
)
def test_bad_annotations_are_refused_before_writing(episode, capsys, argv, names):
    ep_dir, _ = episode

    def tree():
        return {
            p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in ep_dir.rglob("*")
            if p.is_file()
        }

    before = tree()
    try:
        rc = main(["annotate", str(ep_dir), *argv])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and names in err[0], err
    assert tree() == before
    assert "masks" not in json.loads((ep_dir / "episode.json").read_text())["frames"][0]
