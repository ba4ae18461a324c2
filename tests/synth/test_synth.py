import json

import cv2
import numpy as np
import pytest

from taskverify.config import SynthConfig
from taskverify.dataset import Workspace, write_json
from taskverify.errors import InputError
from taskverify.geometry import angular_distance
from taskverify.synth import (
    BLENDS,
    SynthGenerator,
    build_generator,
    generate_dataset,
    mask_box,
    paste,
    preview_sheet,
)
from taskverify.synth.backgrounds import load_background_folder, procedural_background
from taskverify.synth.toy import bar_cutout, toy_sources
from taskverify.tasks import category_names, load_task


def mask_axis_angle(mask):
    m = cv2.moments(mask.astype(np.uint8), binaryImage=True)
    return 0.5 * np.arctan2(2 * m["mu11"], m["mu20"] - m["mu02"])


@pytest.mark.parametrize("seed", range(6))
def test_paste_label_agrees_with_pixels(seed):
    rng = np.random.default_rng(seed)
    cut = bar_cutout(int(rng.integers(30, 80)), int(rng.integers(8, 20)), (200, 50, 50), "object")
    img = np.zeros((320, 400, 3), np.uint8)
    x, y = rng.uniform(100, 300), rng.uniform(100, 220)
    rot, scale = rng.uniform(-np.pi, np.pi), rng.uniform(0.7, 1.4)
    res = paste(img, cut, x, y, rot, scale, "none", rng)
    ys, xs = np.nonzero(res.mask)
    assert abs(xs.mean() - x) < 0.5 and abs(ys.mean() - y) < 0.5  # centroid = labelled centre
    assert angular_distance(mask_axis_angle(res.mask), res.theta, 2) < 0.03
    assert res.theta == pytest.approx(rot)  # the bar's own theta is 0
    assert res.area == res.mask.sum()  # fully inside the image
    assert (img[res.mask] > 0).any()


def test_truncated_paste():
    rng = np.random.default_rng(0)
    cut = bar_cutout(60, 14, (200, 50, 50), "object")
    img = np.zeros((320, 400, 3), np.uint8)
    res = paste(img, cut, 5.0, 100.0, 0.0, 1.0, "none", rng)
    box = mask_box(res.mask)
    assert box[0] == -0.5  # clipped at the border
    assert 0.3 < res.mask.sum() / res.area < 0.7  # about half outside


@pytest.mark.parametrize("blend", BLENDS)
def test_every_blend_keeps_the_part_in_place(blend):
    rng = np.random.default_rng(1)
    cut = bar_cutout(50, 16, (250, 250, 250), "object")
    img = np.zeros((100, 100, 3), np.uint8)
    res = paste(img, cut, 50, 50, 0.3, 1.0, blend, rng)
    gray = img.sum(2).astype(float)
    ys, xs = np.nonzero(gray)
    cx = (xs * gray[ys, xs]).sum() / gray[ys, xs].sum()
    cy = (ys * gray[ys, xs]).sum() / gray[ys, xs].sum()
    assert abs(cx - 50) < 1.0 and abs(cy - 50) < 1.0
    assert res.mask.sum() > 0


def make_gen(seed=0, **cfg):
    srcs = [toy_sources("insertion", 0), toy_sources("toolbox", 1)]
    cats = category_names([s.spec for s in srcs])
    return SynthGenerator(srcs, cats, SynthConfig(**cfg), seed=seed)


def test_generator_labels_match_visible_masks():
    gen = make_gen(occlusion_probability=0.7, distractors=4)
    n_labels = 0
    for i in range(40):
        s = gen.sample(i, with_masks=True)
        assert s.image.shape == (320, 400, 3) and s.image.dtype == np.uint8
        for lab in s.labels:
            n_labels += 1
            x0, y0, x1, y1 = lab["box"]
            ys, xs = np.nonzero(lab["mask"])
            assert xs.min() - 0.5 >= x0 and xs.max() + 0.5 <= x1  # box encloses the mask
            assert ys.min() - 0.5 >= y0 and ys.max() + 0.5 <= y1
            assert lab["visible_fraction"] >= 0.3
            assert lab["role"] in ("object", "target", "success")
            name = gen.categories[lab["category_id"] - 1]
            assert name.startswith(lab["task"] + "/")
            spec = load_task(lab["task"])
            order = spec.symmetry_order
            period = 2 * np.pi / order
            assert -period / 2 <= lab["theta"] < period / 2
    assert n_labels > 40


def test_generator_is_deterministic():
    a, b = make_gen(seed=3), make_gen(seed=3)
    for i in (0, 7, 19):
        sa, sb = a.sample(i), b.sample(i)
        np.testing.assert_array_equal(sa.image, sb.image)
        assert json.dumps(sa.labels) == json.dumps(sb.labels)
    assert not np.array_equal(a.sample(0).image, a.sample(1).image)
    assert not np.array_equal(a.sample(0).image, make_gen(seed=4).sample(0).image)


def test_success_images_and_object_phases():
    gen = make_gen(success_fraction=0.5)
    roles = [lab["role"] for i in range(60) for lab in gen.sample(i).labels]
    assert roles.count("success") > 10 and roles.count("object") > 10
    phases = [
        lab["phase"]
        for i in range(60)
        for lab in gen.sample(i).labels
        if lab["role"] == "object" and lab["phase"] is not None
    ]
    assert len(phases) > 10
    assert max(phases) <= 0.9 + 1e-9


def test_dataset_on_disk_is_read_by_pycocotools(tmp_path):
    from pycocotools.coco import COCO

    gen = make_gen()
    stats = generate_dataset(gen, tmp_path, count=24, workers=2)
    assert stats["images"] == 24 and stats["annotations"] > 0
    coco = COCO(str(tmp_path / "annotations.json"))
    assert len(coco.getImgIds()) == 24
    ann = coco.loadAnns(coco.getAnnIds())[0]
    for key in ("center", "theta", "instance", "phase", "role", "task"):
        assert key in ann
    img = cv2.imread(str(tmp_path / coco.loadImgs(ann["image_id"])[0]["file_name"]))
    assert img.shape == (320, 400, 3)
    # The same seed writes the same labels whatever the number of workers.
    generate_dataset(make_gen(), tmp_path / "one", count=24, workers=1)
    a = json.loads((tmp_path / "annotations.json").read_text())["annotations"]
    b = json.loads((tmp_path / "one" / "annotations.json").read_text())["annotations"]
    assert a == b


def test_preview_sheet():
    sheet = preview_sheet(make_gen(), 6, columns=3)
    assert sheet.shape == (640, 1200, 3)


def test_backgrounds(tmp_path):
    bg = procedural_background(np.random.default_rng(0))
    assert bg.shape == (320, 400, 3) and bg.std() > 1
    with pytest.raises(InputError, match="no images"):
        load_background_folder(tmp_path)
    cv2.imwrite(str(tmp_path / "a.jpg"), np.zeros((600, 900, 3), np.uint8))
    (tmp_path / "b.png").write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    with pytest.raises(InputError, match="b.png"):
        load_background_folder(tmp_path)
    (tmp_path / "b.png").unlink()
    assert load_background_folder(tmp_path)[0].shape == (320, 400, 3)


def test_workspace_without_extraction_names_missing_piece(tmp_path):
    ws = Workspace(tmp_path / "ws")
    ws.create()
    spec = load_task("insertion")
    with pytest.raises(InputError, match=r"cutouts.json: missing: run `taskverify extract"):
        build_generator(ws, [spec], SynthConfig(), 0)
    d = ws.extraction("insertion")
    write_json(d / "cutouts.json", [])
    write_json(d / "trajectories.json", {"task": "insertion", "demos": []})
    with pytest.raises(InputError, match="no tracked object"):
        build_generator(ws, [spec], SynthConfig(), 0)


def test_banked_noise_is_seeded_gaussian_and_saturating():
    import pickle

    import albumentations as A

    from taskverify.synth.noise import BankedGaussNoise

    grey = np.full((320, 400, 3), 128, np.uint8)
    t = A.Compose([BankedGaussNoise(std_range=(0.03, 0.03), p=1.0)], seed=0)
    t.set_random_seed(5)
    a = t(image=grey)["image"]
    t.set_random_seed(5)
    assert np.array_equal(a, t(image=grey)["image"])  # a function of the seed
    t.set_random_seed(6)
    assert not np.array_equal(a, t(image=grey)["image"])
    d = a.astype(float) - 128
    assert abs(d.mean()) < 0.2 and abs(d.std() - 0.03 * 255) < 0.3  # the asked std
    white = np.full((32, 40, 3), 255, np.uint8)
    assert t(image=white)["image"].dtype == np.uint8  # saturates, never wraps around
    assert t(image=white)["image"].min() < 255 and t(image=white)["image"].max() == 255
    noise = t.transforms[0]
    assert noise._bank is not None
    assert pickle.loads(pickle.dumps(noise))._bank is None  # workers remake the bank
    with pytest.raises(ValueError, match="std_range"):
        BankedGaussNoise(std_range=(0.05, 0.01))
    with pytest.raises(ValueError, match="grain"):
        BankedGaussNoise(grain=0.0)
    # grain 0.5: drawn at half resolution and upsampled bilinearly (GaussNoise's
    # noise_scale_factor): neighbours correlate, the per-pixel spread shrinks accordingly
    coarse = A.Compose([BankedGaussNoise(std_range=(0.03, 0.03), grain=0.5, p=1.0)], seed=0)
    d = coarse(image=grey)["image"].astype(float) - 128
    assert d.shape == grey.shape
    assert np.corrcoef(d[:, :-1].ravel(), d[:, 1:].ravel())[0, 1] > 0.6
    assert 0.5 * 0.03 * 255 < d.std() < 0.75 * 0.03 * 255


def test_paste_region_and_full_mask_agree():
    cut = bar_cutout(60, 14, (200, 40, 30), "object", "x", "insertion")
    img = np.zeros((320, 400, 3), np.uint8)
    res = paste(img, cut, 390.0, 100.0, 0.4, 1.0, "none", np.random.default_rng(0))
    rows, cols = res.region
    assert res.local.shape == (rows.stop - rows.start, cols.stop - cols.start)
    full = res.mask
    assert full.shape == (320, 400) and full.sum() == res.local.sum() > 0
    assert not full[:, : cols.start].any() and full[rows, cols].sum() == full.sum()
    assert res.area > full.sum()  # truncated at the right edge: part of it is outside
    miss = paste(img, cut, -500.0, -500.0, 0.0, 1.0, "none", np.random.default_rng(0))
    assert miss.mask.sum() == 0 and miss.local.size == 0 and miss.area > 0
