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


def test_recolored_turns_the_hue_and_keeps_the_rest():
    from taskverify.synth.compose import recolored

    cut = bar_cutout(30, 8, (200, 30, 30), "object")  # red, with a darker red stripe
    cut.rgba[2:4, 2:8, :3] = 128  # a grey patch
    out = recolored(cut, 0.5, 1.0)
    assert out.center == cut.center and out.theta == cut.theta and out.role == cut.role
    np.testing.assert_array_equal(out.rgba[..., 3], cut.rgba[..., 3])
    np.testing.assert_array_equal(out.rgba[2:4, 2:8, :3], cut.rgba[2:4, 2:8, :3])  # grey stays
    r, g, b = out.rgba[6, 20, :3].astype(int)
    assert r < 60 and g > 150 and b > 150  # red -> cyan
    pale = recolored(cut, 0.0, 0.0).rgba[6, 20, :3].astype(int)
    assert pale.max() - pale.min() <= 2  # no saturation: grey
    assert cut.rgba[6, 20, 0] == 200  # the original is not changed


def _two_faced_cut():
    """A 40 x 60 box seen as two faces: the left lit (200), the right in shade (100)."""
    from taskverify.synth.compose import Cutout

    rgba = np.zeros((40, 60, 4), np.uint8)
    rgba[:, :30, :3] = 200
    rgba[:, 30:, :3] = 100
    rgba[..., 3] = 255
    rgba[:5, :, 3] = 0  # a transparent top band
    return Cutout(rgba, (30.0, 22.0), 0.3, role="object")


def test_retextured_keeps_the_mask_and_the_shading_and_changes_the_surface():
    from taskverify.synth.compose import TEXTURES, retextured

    cut = _two_faced_cut()
    for k, kind in enumerate(TEXTURES):
        out = retextured(cut, np.random.default_rng(k), kind)
        assert out.center == cut.center and out.theta == cut.theta and out.role == cut.role
        np.testing.assert_array_equal(out.rgba[..., 3], cut.rgba[..., 3])
        lit = np.unique(out.rgba[5:, :30, :3].reshape(-1, 3), axis=0).astype(float)
        shade = np.unique(out.rgba[5:, 30:, :3].reshape(-1, 3), axis=0).astype(float)
        # one surface colour, or two, on each face
        assert len(lit) == len(shade) == (1 if kind == "plain" else 2), (kind, lit, shade)
        # the shaded face shows the same colours at half the brightness, as before
        for c in shade:
            assert np.abs(lit * 0.5 - c).max(axis=1).min() <= 1.5, (kind, c, lit)
    assert (cut.rgba[5:, :30, :3] == 200).all()  # the original is not changed
    surfaces = [retextured(cut, np.random.default_rng(s)).rgba[20, 10, :3] for s in range(6)]
    assert len({tuple(c) for c in surfaces}) > 3  # random colours
    with pytest.raises(ValueError, match="unknown texture"):
        retextured(cut, np.random.default_rng(0), "marble")


def test_generator_retextures_labelled_parts_only_when_asked():
    plain = make_gen(distractors=0)  # off by default
    on = make_gen(distractors=0, retexture_probability=1.0)
    changed, parts, finished = 0, 0, 0
    for i in range(16):
        a, c = plain.sample(i, with_masks=True), on.sample(i, with_masks=True)
        # textures draw from their own stream: the same layout and labels
        assert [lab["box"] for lab in a.labels] == [lab["box"] for lab in c.labels]
        for la in a.labels:
            m = la["mask"]
            diff = np.abs(a.image[m].astype(int) - c.image[m].astype(int)).mean()
            if la["role"] == "success":
                # the completed task keeps its look (photometric jitter aside)
                finished += 1
                assert diff < 10, (i, diff)
            else:
                parts += 1
                changed += int(diff > 10)
    assert finished >= 2 and parts >= 8
    assert changed >= 0.75 * parts, (changed, parts)


def test_near_misses_sit_off_where_the_demonstrations_finished():
    """With near_miss_fraction 1 every object is pasted at a finished pose (phase > 0.9) of
    the toy track, moved 10-40 px off it; the target and the object share the shift."""
    gen = make_gen(success_fraction=0.0, distractors=0, near_miss_fraction=1.0)
    dists = []
    for i in range(40):
        labs = {lab["role"]: lab for lab in gen.sample(i).labels}
        if "object" not in labs or "target" not in labs:
            continue  # truncated or hidden
        k = labs["object"]["phase"]
        assert k > 0.9
        shift = np.subtract(labs["target"]["center"], (200.0, 200.0))  # toy target: (200, 200)
        finished = np.array([120 + 80 * k, 60 + 120 * k]) + shift  # the toy track at phase k
        dists.append(np.linalg.norm(np.subtract(labs["object"]["center"], finished)))
    assert len(dists) > 20
    assert 9.0 <= min(dists) and max(dists) <= 41.0, (min(dists), max(dists))
    assert max(dists) - min(dists) > 15  # spread over the range, not one distance


def _label_hues(gen, n=30):
    hues = []
    for i in range(n):
        s = gen.sample(i, with_masks=True)
        hsv = cv2.cvtColor(s.image, cv2.COLOR_RGB2HSV)
        for lab in s.labels:
            if lab["role"] == "object":
                h = hsv[..., 0][lab["mask"]].astype(float) * np.pi / 90  # radians
                hues.append(np.angle(np.mean(np.exp(1j * h))))
    return np.asarray(hues)


def test_generator_recolours_labelled_parts():
    def spread(h):  # circular standard deviation of the parts' mean hues
        return np.sqrt(-2 * np.log(np.abs(np.mean(np.exp(1j * h)))))

    same = _label_hues(make_gen(recolor_probability=0.0, distractors=0))
    varied = _label_hues(make_gen(recolor_probability=1.0, distractors=0))
    assert len(same) > 5 and len(varied) > 5
    assert spread(varied) > 2 * spread(same) + 0.3


def test_a_hand_comes_with_its_sleeve_reaching_up_out_of_it():
    from types import SimpleNamespace

    local = np.zeros((40, 80), bool)
    local[10:30, 10:70] = True  # a 60 x 20 part pasted at rows 150-190, columns 160-240
    part = SimpleNamespace(local=local, region=(slice(150, 190), slice(160, 240)))
    hidden = {}
    for p in (0.0, 1.0):
        gen = make_gen(sleeve_probability=p)
        image = np.full((320, 400, 3), 128, np.uint8)
        owner = np.zeros((320, 400), np.int16)
        gen._hand(image, owner, part, np.random.default_rng(4))
        hidden[p] = owner == -1
    assert hidden[1.0].sum() > 1.5 * hidden[0.0].sum()
    assert (hidden[0.0] & ~hidden[1.0]).sum() == 0  # the same hand, and more
    rows = np.flatnonzero(hidden[1.0].any(axis=1))
    assert rows.min() < np.flatnonzero(hidden[0.0].any(axis=1)).min() - 30  # up, out of it
