import json
import shutil

import numpy as np
import pytest

from taskverify.dataset import read_coco, write_coco
from taskverify.errors import InputError
from taskverify.geometry.angles import wrap_to_symmetry
from taskverify.models.data import CocoSamples, GeneratedSamples, open_samples, split_train_val
from taskverify.models.toy import TOY_CLASS_NAMES, TOY_SYMMETRY_ORDERS, ToySamples


def test_toy_samples_are_a_function_of_seed_and_index():
    a, b = ToySamples(3, seed=1, width=80, height=64), ToySamples(3, seed=1, width=80, height=64)
    s0, s0_again, s1 = a[0], b[0], a[1]
    np.testing.assert_array_equal(s0.image, s0_again.image)
    np.testing.assert_array_equal(s0.boxes, s0_again.boxes)
    assert not np.array_equal(s0.image, s1.image)
    with pytest.raises(IndexError):
        a[3]


def test_toy_annotations_are_consistent():
    src = ToySamples(20, seed=2, width=160, height=128)
    for i in range(len(src)):
        s = src[i]
        assert s.image.shape == (128, 160, 3) and s.image.dtype == np.uint8
        assert np.all(s.boxes[:, :2] >= 0) and np.all(s.boxes[:, 2] <= 159)
        assert np.all(s.boxes[:, 3] <= 127) and np.all(s.boxes[:, 2:] > s.boxes[:, :2])
        for label, theta in zip(s.labels, s.thetas, strict=True):
            order = TOY_SYMMETRY_ORDERS[TOY_CLASS_NAMES[label - 1]]
            assert theta == pytest.approx(wrap_to_symmetry(float(theta), order), abs=1e-6)


def test_coco_samples_read_the_toy_file(toy_coco):
    src = CocoSamples(toy_coco)
    assert src.class_names == TOY_CLASS_NAMES  # "task/name" from supercategory + name
    toy = ToySamples(12, seed=5, width=80, height=64, length_range=(12.0, 30.0))
    for i in (0, 5):
        s, ref = src[i], toy[i]
        np.testing.assert_allclose(s.boxes, ref.boxes, atol=1e-4)
        np.testing.assert_array_equal(s.labels, ref.labels)
        np.testing.assert_allclose(s.centers, ref.centers, atol=1e-4)
        np.testing.assert_allclose(s.thetas, ref.thetas, atol=1e-6)
        # JPEG: close to, not equal to, the rendered image
        assert np.abs(s.image.astype(int) - ref.image).mean() < 8
        np.testing.assert_array_equal(src.labels(i), ref.labels)


def test_class_names_follow_the_task_field_and_unknown_classes_are_named(tmp_path, toy_coco):
    doc = read_coco(toy_coco)
    for c in doc["categories"]:
        c.pop("supercategory")  # the annotation's task field alone must do
    path = tmp_path / "coco.json"
    write_coco(path, doc["images"], doc["annotations"], doc["categories"])
    shutil.copytree(toy_coco.parent / "images", tmp_path / "images")  # a link would be refused
    assert CocoSamples(path).class_names == TOY_CLASS_NAMES
    with pytest.raises(
        InputError,
        match=r"coco.json: annotations\[\d+\].category_id: class .insertion/peg. is not one",
    ):
        CocoSamples(path, class_names=TOY_CLASS_NAMES[1:])


def test_image_paths_must_stay_inside_the_image_folder(tmp_path, toy_coco):
    doc = json.loads(toy_coco.read_text())
    doc["images"][0]["file_name"] = "../outside.jpg"
    path = tmp_path / "coco.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="must be relative and stay inside"):
        CocoSamples(path)


def test_missing_image_is_named(tmp_path, toy_coco):
    doc = json.loads(toy_coco.read_text())
    path = tmp_path / "coco.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="000000.jpg: image file not found"):
        CocoSamples(path)[0]


def test_split_is_seeded_and_disjoint():
    src = ToySamples(20, seed=0, width=80, height=64)
    train, val = split_train_val(src, 0.25, seed=3)
    train2, val2 = split_train_val(src, 0.25, seed=3)
    assert train.indices == train2.indices and val.indices == val2.indices
    assert len(val) == 5 and not set(train.indices) & set(val.indices)
    assert split_train_val(src, 0.0, seed=3) == (src, None)


def test_generated_samples_and_class_checks():
    toy = ToySamples(4, seed=0, width=80, height=64)
    gen = GeneratedSamples(lambda rng, i: toy.render(rng)[0], 4, TOY_CLASS_NAMES, seed=0)
    np.testing.assert_array_equal(gen[2].image, toy[2].image)
    assert open_samples(gen, TOY_CLASS_NAMES) is gen
    with pytest.raises(InputError, match="differ from the model's"):
        open_samples(gen, TOY_CLASS_NAMES[::-1])
