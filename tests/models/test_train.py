import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from taskverify.errors import InputError
from taskverify.models import GeneratedSamples, train_detector, train_regressor
from taskverify.models.checkpoint import CONFIG_FILE
from taskverify.models.toy import TOY_CLASS_NAMES, TOY_SYMMETRY_ORDERS, ToySamples
from taskverify.models.train import learning_rate, resolve_device


class Interrupt(Exception):
    pass


def _stop_at(n):
    def on_step(step, info):
        if step == n:
            raise Interrupt

    return on_step


def _same_weights(a, b):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    return all(torch.equal(sa[k], sb[k]) for k in sa)


def test_learning_rate_schedule():
    lr = [learning_rate(s, 0.1, 100, 10, (0.5, 0.8)) for s in range(100)]
    assert lr[0] == pytest.approx(1e-4)  # warm-up starts at base / 1000
    assert lr[5] == pytest.approx(0.1 * (1e-3 * 0.5 + 0.5))
    assert lr[10] == lr[49] == pytest.approx(0.1)
    assert lr[50] == lr[79] == pytest.approx(0.01)
    assert lr[80] == lr[99] == pytest.approx(0.001)


def test_device_resolution():
    assert resolve_device("cpu").type == "cpu"
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(InputError, match="train.device"):
        resolve_device("tpu")


def test_detector_training_records_validation(toy_coco, tiny_cfg, tmp_path):
    result = train_detector(toy_coco, tmp_path / "det", tiny_cfg, seed=1)
    assert result.step == 4 and not result.model.training
    assert [h["step"] for h in result.history] == [2, 4]
    last = result.history[-1]
    for key in ("train_loss", "val_loss", "recall", "mean_iou", "precision", "lr"):
        assert key in last
    assert 0.0 <= last["recall"] <= 1.0 and last["val_loss"] > 0
    assert result.samples_per_second > 0


def test_regressor_training_records_validation(toy_coco, tiny_cfg, tmp_path):
    result = train_regressor(toy_coco, tmp_path / "reg", TOY_SYMMETRY_ORDERS, tiny_cfg)
    last = result.history[-1]
    assert last["val_loss"] == pytest.approx(last["val_position"] + last["val_angle"])
    assert last["center_error_px"] > 0 and last["box_center_error_px"] > 0
    assert 0 <= last["theta_error_rad"] <= np.pi


@pytest.mark.parametrize("kind", ["detector", "regressor"])
def test_resume_gives_the_same_weights_as_an_uninterrupted_run(kind, toy_coco, tiny_cfg, tmp_path):
    cfg = dataclasses.replace(tiny_cfg, checkpoint_every=100, val_every=3)

    def run(out, **kw):
        if kind == "detector":
            return train_detector(toy_coco, out, cfg, seed=2, **kw)
        return train_regressor(toy_coco, out, TOY_SYMMETRY_ORDERS, cfg, seed=2, **kw)

    full = run(tmp_path / "full")
    with pytest.raises(Interrupt):
        run(tmp_path / "cut", on_step=_stop_at(1))
    saved = json.loads((tmp_path / "cut" / CONFIG_FILE).read_text())
    assert saved["step"] == 1 and not saved["complete"]
    resumed = run(tmp_path / "cut")
    assert resumed.step == full.step == 4
    assert _same_weights(full.model, resumed.model)
    assert resumed.history == full.history
    # A complete checkpoint is returned as it is, without training.
    again = run(tmp_path / "cut")
    assert again.seconds == 0.0 and _same_weights(again.model, full.model)


def test_other_settings_start_over(toy_coco, tiny_cfg, tmp_path):
    train_detector(toy_coco, tmp_path / "det", tiny_cfg, seed=0)
    other = dataclasses.replace(tiny_cfg, detector_lr=0.005)
    result = train_detector(toy_coco, tmp_path / "det", other, seed=0)
    assert result.seconds > 0  # trained again rather than returning the old model
    saved = json.loads((tmp_path / "det" / CONFIG_FILE).read_text())
    assert saved["train"]["detector_lr"] == 0.005


def test_a_moved_training_set_keeps_the_checkpoint_and_new_labels_do_not(
    toy_coco, tiny_cfg, tmp_path
):
    first = train_detector(toy_coco, tmp_path / "det", tiny_cfg, seed=0)
    shutil.copytree(Path(toy_coco).parent, tmp_path / "moved")
    moved = tmp_path / "moved" / Path(toy_coco).name
    again = train_detector(moved, tmp_path / "det", tiny_cfg, seed=0)
    assert again.seconds == 0.0 and _same_weights(again.model, first.model)
    doc = json.loads(moved.read_text())
    doc["annotations"] = doc["annotations"][1:]  # one label fewer: another training set
    moved.write_text(json.dumps(doc))
    assert train_detector(moved, tmp_path / "det", tiny_cfg, seed=0).seconds > 0


def test_settings_of_the_other_network_keep_a_checkpoint(toy_coco, tiny_cfg, tmp_path):
    train_detector(toy_coco, tmp_path / "det", tiny_cfg, seed=0)
    train_regressor(toy_coco, tmp_path / "reg", TOY_SYMMETRY_ORDERS, tiny_cfg, seed=0)
    regressor_changed = dataclasses.replace(tiny_cfg, regressor_lr=0.003, angle_weight=2.0)
    detector_changed = dataclasses.replace(tiny_cfg, detector_lr=0.005)
    kept = train_detector(toy_coco, tmp_path / "det", regressor_changed, seed=0)
    assert kept.seconds == 0.0  # the detector's own settings are the same: not retrained
    kept = train_regressor(
        toy_coco, tmp_path / "reg", TOY_SYMMETRY_ORDERS, detector_changed, seed=0
    )
    assert kept.seconds == 0.0
    shared = dataclasses.replace(tiny_cfg, weight_decay=1e-3)  # used by both
    again = train_regressor(toy_coco, tmp_path / "reg", TOY_SYMMETRY_ORDERS, shared, seed=0)
    assert again.seconds > 0


def test_other_data_start_over(toy_coco, tiny_cfg, tmp_path):
    # Same number of images, one annotation moved: the checkpoint must not be reused.
    first = train_detector(toy_coco, tmp_path / "det", tiny_cfg)
    doc = json.loads(toy_coco.read_text())
    doc["annotations"][0]["bbox"][0] += 1.0
    other = tmp_path / "coco.json"
    other.write_text(json.dumps(doc))
    again = train_detector(other, tmp_path / "det", tiny_cfg, image_dir=toy_coco.parent)
    assert first.seconds > 0 and again.seconds > 0
    same = train_detector(other, tmp_path / "det", tiny_cfg, image_dir=toy_coco.parent)
    assert same.seconds == 0.0  # now complete for this data


def test_seed_changes_the_result(toy_coco, tiny_cfg, tmp_path):
    a = train_regressor(toy_coco, tmp_path / "a", TOY_SYMMETRY_ORDERS, tiny_cfg, seed=0)
    b = train_regressor(toy_coco, tmp_path / "b", TOY_SYMMETRY_ORDERS, tiny_cfg, seed=1)
    assert not _same_weights(a.model, b.model)


def test_generated_samples_give_the_same_weights_with_workers(tiny_cfg, tmp_path):
    # On-the-fly samples (synthesis inside the loader) in a worker process give the same
    # weights as in the main process: every random draw depends on (seed, step) only.
    toy = ToySamples(16, seed=4, width=80, height=64, length_range=(14.0, 30.0))
    gen = GeneratedSamples(_render, 16, TOY_CLASS_NAMES, seed=4)
    cfg = dataclasses.replace(tiny_cfg, regressor_iterations=3, val_fraction=0.0)
    main = train_regressor(gen, tmp_path / "main", TOY_SYMMETRY_ORDERS, cfg)
    workers = train_regressor(
        gen, tmp_path / "workers", TOY_SYMMETRY_ORDERS, dataclasses.replace(cfg, workers=1)
    )
    assert _same_weights(main.model, workers.model)
    assert np.array_equal(gen[3].image, toy[3].image)


def _render(rng, index):
    return ToySamples(1, width=80, height=64, length_range=(14.0, 30.0)).render(rng)[0]


def test_training_classes_must_exist(toy_coco, tiny_cfg, tmp_path):
    with pytest.raises(InputError, match="unknown classes"):
        train_regressor(
            toy_coco, tmp_path / "r", TOY_SYMMETRY_ORDERS, tiny_cfg, classes=["no/such"]
        )


def test_torch_settings_are_restored(toy_coco, tiny_cfg, tmp_path):
    threads = torch.get_num_threads()
    det = torch.are_deterministic_algorithms_enabled()
    train_regressor(toy_coco, tmp_path / "r", TOY_SYMMETRY_ORDERS, tiny_cfg)
    assert torch.get_num_threads() == threads
    assert torch.are_deterministic_algorithms_enabled() == det


def test_regressor_crops_from_a_window_equal_crops_from_the_whole_image(toy_coco):
    from taskverify.models.data import CocoSamples
    from taskverify.models.regressor import crop_boxes, crop_windows
    from taskverify.models.regressor_training import _RegressorBatch

    src = CocoSamples(toy_coco)
    maker = _RegressorBatch(src, 32, 0.3, 0.3, None, crop_windows)
    checked = 0
    for i in range(len(src)):
        sample = src[i]
        for k in range(len(sample.boxes)):
            crop, _, box, _, _ = maker.item(sample, k, np.random.default_rng([i, k]))
            whole = torch.from_numpy(np.ascontiguousarray(sample.image)).permute(2, 0, 1) / 255.0
            expected = crop_boxes(whole.float(), box[None], 32)[0]  # box: the window
            assert torch.allclose(crop, expected, atol=1e-4)
            checked += 1
    assert checked >= len(src)


def test_coco_samples_cache_returns_the_same_pixels(toy_coco):
    from taskverify.models.data import CocoSamples

    cached, uncached = CocoSamples(toy_coco), CocoSamples(toy_coco, cache_mb=0)
    for i in range(len(cached)):
        first = cached[i].image
        assert cached[i].image is first  # decoded once
        assert np.array_equal(first, uncached[i].image)
        assert uncached[i].image is not uncached[i].image
