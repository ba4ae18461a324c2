import json

import numpy as np
import pytest

from taskverify.dataset import (
    Episode,
    EpisodeWriter,
    Workspace,
    find_episodes,
    read_cameras,
    read_coco,
    write_cameras,
    write_coco,
)
from taskverify.errors import InputError
from taskverify.geometry import PinholeCamera


def two_cameras():
    return {
        "base": PinholeCamera.look_at("base", [1, 0, 1], [0, 0, 0]),
        "side": PinholeCamera.look_at("side", [0, 1, 1], [0, 0, 0]),
    }


def test_cameras_round_trip_and_missing_camera(tmp_path):
    p = tmp_path / "cameras.json"
    write_cameras(p, two_cameras())
    cams = read_cameras(p, required=("base", "side"))
    np.testing.assert_allclose(
        cams["side"].projection_matrix, two_cameras()["side"].projection_matrix
    )
    doc = json.loads(p.read_text())
    del doc["cameras"]["side"]
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError) as info:
        read_cameras(p, required=("base", "side"))
    assert info.value.field == "cameras.side" and "cameras.json" in str(info.value)
    doc["cameras"]["side"] = {
        "K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "R": [[1, 0, 0]],
        "t": [0, 0, 0],
        "width": 4,
        "height": 4,
    }
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"cameras.side.R: expected shape \(3, 3\)"):
        read_cameras(p)


def make_episode(folder, n=3, truth=True):
    rng = np.random.default_rng(0)
    with EpisodeWriter(
        folder,
        task="insertion",
        instance="red_square_peg",
        split="learned",
        kind="demo",
        cameras=["base", "side"],
        mask_labels={"object": 1, "target": 2},
    ) as w:
        for i in range(n):
            imgs = {c: rng.integers(0, 255, (16, 20, 3), dtype=np.uint8) for c in ("base", "side")}
            masks = {"base": np.full((16, 20), 1, np.uint8)}
            w.add_frame(0.1 * i, imgs, masks, {"success": False, "phase": i / n} if truth else None)
    return imgs


def test_episode_round_trip(tmp_path):
    last = make_episode(tmp_path / "ep0")
    ep = Episode.load(tmp_path / "ep0")
    assert len(ep) == 3 and ep.cameras == ["base", "side"]
    np.testing.assert_array_equal(ep.image(2, "side"), last["side"])
    assert ep.mask(0, "base").max() == 1 and ep.mask(0, "side") is None
    assert ep.truth(1)["phase"] == pytest.approx(1 / 3)


def test_unfinished_episode_is_skipped(tmp_path):
    make_episode(tmp_path / "a")
    with (
        pytest.raises(RuntimeError),
        EpisodeWriter(
            tmp_path / "b", task="t", instance="i", split="learned", kind="demo", cameras=["base"]
        ) as w,
    ):
        w.add_frame(0.0, {"base": np.zeros((4, 4, 3), np.uint8)})
        raise RuntimeError("killed")
    assert [e.root.name for e in find_episodes(tmp_path)] == ["a"]


def test_episode_validation(tmp_path):
    make_episode(tmp_path / "ep")
    p = tmp_path / "ep" / "episode.json"
    doc = json.loads(p.read_text())
    del doc["frames"][1]["images"]["side"]
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"episode.json: frames\[1\].images.side: missing"):
        Episode.load(tmp_path / "ep")
    doc["frames"][1]["images"]["side"] = "../../escape.png"
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="inside"):
        Episode.load(tmp_path / "ep")
    doc["version"] = 99
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="version"):
        Episode.load(tmp_path / "ep")


def coco_doc():
    images = [{"id": 1, "file_name": "a.jpg", "width": 400, "height": 320}]
    anns = [
        {
            "id": 1,
            "image_id": 1,
            "category_id": 1,
            "bbox": [10, 20, 30, 40],
            "area": 1200,
            "iscrowd": 0,
            "center": [25.0, 40.0],
            "theta": 0.3,
            "instance": "red_square_peg",
            "phase": 0.5,
            "task": "insertion",
            "role": "object",
        }
    ]
    cats = [{"id": 1, "name": "peg", "supercategory": "insertion"}]
    return images, anns, cats


def test_coco_written_is_read_by_pycocotools(tmp_path):
    from pycocotools.coco import COCO

    p = tmp_path / "annotations.json"
    write_coco(p, *coco_doc())
    coco = COCO(str(p))
    assert coco.getAnnIds(imgIds=[1]) == [1]
    assert coco.loadAnns(1)[0]["theta"] == 0.3
    assert read_coco(p)["annotations"][0]["center"] == [25.0, 40.0]


def test_coco_truncated_and_bad_fields(tmp_path):
    p = tmp_path / "annotations.json"
    write_coco(p, *coco_doc())
    text = p.read_text()
    p.write_text(text[: len(text) // 2])
    with pytest.raises(InputError, match="annotations.json: truncated JSON"):
        read_coco(p)
    images, anns, cats = coco_doc()
    anns[0]["bbox"] = [1, 2, -3, 4]
    with pytest.raises(InputError, match=r"annotations\[0\].bbox"):
        write_coco(p, images, anns, cats)
    anns[0]["bbox"] = [1, 2, 3, 4]
    anns[0]["image_id"] = 7
    with pytest.raises(InputError, match=r"annotations\[0\].image_id"):
        write_coco(p, images, anns, cats)


def test_coco_duplicate_ids_are_refused(tmp_path):
    import json

    p = tmp_path / "annotations.json"
    write_coco(p, *coco_doc())
    doc = json.loads(p.read_text())
    doc["images"].append(dict(doc["images"][0], file_name="other.png"))
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"images\[1\].id: image id 1 appears twice"):
        read_coco(p)
    doc = json.loads(p.read_text())
    doc["images"].pop()
    doc["categories"].append(dict(doc["categories"][0], name="hole"))
    p.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"categories\[1\].id"):
        read_coco(p)


def test_workspace_done_markers(tmp_path):
    ws = Workspace(tmp_path / "ws")
    ws.create(profile="quick", seed=0)
    assert ws.check()["profile"] == "quick"
    assert not ws.is_done("synth", "abc")
    ws.mark_done("synth", "abc", count=3)
    assert ws.is_done("synth", "abc") and not ws.is_done("synth", "abd")
    ws.mark_done("recordings", "h1", key="insertion")
    assert ws.is_done("recordings", "h1", key="insertion")
    assert not ws.is_done("recordings", "h1", key="toolbox")
    ws.manifest_path.write_text('{"version": 0}')
    with pytest.raises(InputError, match="another taskverify version"):
        ws.check()
