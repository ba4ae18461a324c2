import json
import shutil

import numpy as np
import pytest

from taskverify.errors import InputError
from taskverify.models import (
    CocoSamples,
    detect,
    load_detector,
    load_regressor,
    predict_poses,
    train_detector,
    train_regressor,
)
from taskverify.models.checkpoint import CONFIG_FILE, MODEL_FILE, OPTIMIZER_FILE
from taskverify.models.toy import TOY_CLASS_NAMES, TOY_SYMMETRY_ORDERS


@pytest.fixture(scope="module")
def trained(toy_coco, tmp_path_factory):
    """A detector and a regressor, each trained 2 steps on the toy set."""
    from taskverify.config import TrainConfig

    cfg = TrainConfig(
        detector_min_size=64,
        detector_max_size=80,
        detector_iterations=2,
        detector_batch=2,
        detector_rois_per_image=32,
        detector_rpn_pre_nms=200,
        detector_rpn_post_nms=100,
        regressor_crop=32,
        regressor_iterations=2,
        regressor_batch=4,
        val_images=2,
        threads=1,
        device="cpu",
    )
    root = tmp_path_factory.mktemp("ckpt")
    det = train_detector(toy_coco, root / "detector", cfg)
    reg = train_regressor(toy_coco, root / "regressor", TOY_SYMMETRY_ORDERS, cfg)
    return root, det, reg


def _copy(root, kind, tmp_path):
    dst = tmp_path / kind
    shutil.copytree(root / kind, dst)
    return dst


def test_files_and_config(trained):
    root, det, _ = trained
    assert sorted(p.name for p in (root / "detector").iterdir()) == sorted(
        [CONFIG_FILE, MODEL_FILE, OPTIMIZER_FILE]
    )
    cfg = json.loads((root / "detector" / CONFIG_FILE).read_text())
    assert cfg["format"] == "taskverify-detector" and cfg["step"] == 2 and cfg["complete"]
    assert cfg["class_names"] == TOY_CLASS_NAMES
    assert cfg["architecture"]["detector_backbone"] == "small"
    reg_cfg = json.loads((root / "regressor" / CONFIG_FILE).read_text())
    assert reg_cfg["symmetry_orders"] == TOY_SYMMETRY_ORDERS
    assert [h["step"] for h in cfg["history"]] == [2] == [h["step"] for h in det.history]


def test_save_then_load_gives_identical_outputs(trained, toy_coco):
    root, det, reg = trained
    image = CocoSamples(toy_coco)[0].image
    loaded = load_detector(root / "detector", TOY_CLASS_NAMES)
    a = detect(det.model, [image], score_threshold=0.0)[0]
    b = detect(loaded, [image], score_threshold=0.0)[0]
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x["box"], y["box"])
        assert (x["label"], x["score"]) == (y["label"], y["score"])
    loaded_reg = load_regressor(root / "regressor", TOY_CLASS_NAMES)
    boxes = np.array([[5.0, 5.0, 40.0, 30.0], [30.0, 20.0, 70.0, 60.0]])
    np.testing.assert_array_equal(
        predict_poses(reg.model, image, boxes, [1, 6]),
        predict_poses(loaded_reg, image, boxes, [1, 6]),
    )


def test_a_folder_from_before_mirror_averaging_loads_without_it(trained, tmp_path):
    root, _, reg = trained
    assert reg.model.mirror_average and load_regressor(root / "regressor").mirror_average
    old = _copy(root, "regressor", tmp_path)
    cfg = json.loads((old / CONFIG_FILE).read_text())
    del cfg["architecture"]["regressor_mirror_average"]  # as written before the field
    (old / CONFIG_FILE).write_text(json.dumps(cfg))
    loaded = load_regressor(old)
    assert not loaded.mirror_average  # it was trained and evaluated without it
    img = np.random.default_rng(0).integers(0, 255, (64, 80, 3), dtype=np.uint8)
    box = np.array([[10.0, 10.0, 40.0, 30.0]])
    reg.model.mirror_average = False
    try:
        np.testing.assert_allclose(
            predict_poses(loaded, img, box, [1]), predict_poses(reg.model, img, box, [1])
        )
    finally:
        reg.model.mirror_average = True


def test_missing_folder_and_files(trained, tmp_path):
    root, _, _ = trained
    with pytest.raises(InputError, match="nowhere: detector checkpoint folder not found"):
        load_detector(tmp_path / "nowhere")
    d = _copy(root, "detector", tmp_path)
    (d / MODEL_FILE).unlink()
    with pytest.raises(InputError, match=r"model.safetensors: file not found"):
        load_detector(d)
    (d / CONFIG_FILE).unlink()
    with pytest.raises(InputError, match=r"config.json: file not found"):
        load_detector(d)


def test_truncated_safetensors(trained, tmp_path):
    root, _, _ = trained
    d = _copy(root, "regressor", tmp_path)
    data = (d / MODEL_FILE).read_bytes()
    (d / MODEL_FILE).write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match=r"model.safetensors: truncated or corrupt"):
        load_regressor(d)
    (d / MODEL_FILE).write_bytes(b"")
    with pytest.raises(InputError, match=r"model.safetensors: truncated or corrupt"):
        load_regressor(d)


def test_other_classes_and_other_format(trained, tmp_path):
    root, _, _ = trained
    with pytest.raises(InputError, match=r"config.json: class_names: trained for classes"):
        load_detector(root / "detector", TOY_CLASS_NAMES[:-1])
    with pytest.raises(InputError, match="not a regressor checkpoint"):
        load_regressor(root / "detector")
    # A config that names more classes than the weights have: the shapes disagree.
    d = _copy(root, "detector", tmp_path)
    cfg = json.loads((d / CONFIG_FILE).read_text())
    cfg["class_names"].append("extra/class")
    (d / CONFIG_FILE).write_text(json.dumps(cfg))
    with pytest.raises(
        InputError,
        match=r"model.safetensors: tensors of the wrong shape: "
        r"roi_heads.box_predictor.cls_score.weight \(9, 256\) \(expected \(10",
    ):
        load_detector(d)


def test_a_folder_naming_a_removed_option_loads_only_at_its_kept_value(trained, tmp_path):
    from taskverify.models.checkpoint import ARCHITECTURE_REMOVED

    root, _, _ = trained
    d = _copy(root, "detector", tmp_path)
    cfg = json.loads((d / CONFIG_FILE).read_text())
    for key, kept in ARCHITECTURE_REMOVED.items():
        cfg["architecture"][key] = kept  # as written while the option existed
    (d / CONFIG_FILE).write_text(json.dumps(cfg))
    load_detector(d)
    for key, kept in ARCHITECTURE_REMOVED.items():
        cfg["architecture"][key] = not kept
    (d / CONFIG_FILE).write_text(json.dumps(cfg))
    with pytest.raises(InputError, match=r"architecture: trained with .* since removed"):
        load_detector(d)


def test_missing_tensor_and_other_architecture(trained, tmp_path):
    from safetensors.torch import load_file, save_file

    root, _, _ = trained
    d = _copy(root, "regressor", tmp_path)
    tensors = load_file(d / MODEL_FILE)
    meta = {"format": "taskverify-regressor", "step": "2"}
    save_file({k: v for k, v in tensors.items() if k != "head.0.bias"}, d / MODEL_FILE, meta)
    with pytest.raises(InputError, match=r"model.safetensors: missing tensors head.0.bias"):
        load_regressor(d)
    save_file(tensors, d / MODEL_FILE, meta)
    load_regressor(d)  # restored: loads again
    cfg = json.loads((d / CONFIG_FILE).read_text())
    cfg["architecture"]["regressor_head_dim"] = 128
    (d / CONFIG_FILE).write_text(json.dumps(cfg))
    with pytest.raises(InputError, match="tensors of the wrong shape: head.0.weight"):
        load_regressor(d)
    cfg["architecture"]["regressor_magic"] = 1
    (d / CONFIG_FILE).write_text(json.dumps(cfg))
    with pytest.raises(InputError, match=r"architecture: unknown architecture fields"):
        load_regressor(d)


def test_step_mismatch_between_files(trained, tmp_path):
    root, _, _ = trained
    d = _copy(root, "detector", tmp_path)
    cfg = json.loads((d / CONFIG_FILE).read_text())
    cfg["step"] = 1
    (d / CONFIG_FILE).write_text(json.dumps(cfg))
    with pytest.raises(InputError, match="holds step 2 but config.json says step 1"):
        load_detector(d)


def test_checkpoints_are_safetensors_not_pickles(trained):
    root, _, _ = trained
    for kind in ("detector", "regressor"):
        for name in (MODEL_FILE, OPTIMIZER_FILE):
            data = (root / kind / name).read_bytes()
            # safetensors: an 8-byte little-endian header length, then a JSON header
            n = int.from_bytes(data[:8], "little")
            header = json.loads(data[8 : 8 + n])
            assert header["__metadata__"]["step"] == "2"
            assert all(v["dtype"] == "F32" for k, v in header.items() if k != "__metadata__")


@pytest.mark.parametrize("name", ["sgd", "adamw"])
def test_optimizer_state_round_trip(tmp_path, name):
    import torch
    from torch import nn

    from taskverify.config import TrainConfig
    from taskverify.models.checkpoint import load_optimizer, save_checkpoint
    from taskverify.models.train import make_optimizer

    torch.manual_seed(0)
    cfg = TrainConfig(optimizer=name)

    def fresh():
        net = nn.Sequential(nn.Linear(3, 4), nn.ReLU(), nn.Linear(4, 1))
        decay = [p for p in net.parameters() if p.ndim > 1]
        rest = [p for p in net.parameters() if p.ndim <= 1]
        return net, make_optimizer(cfg, decay, rest, 0.01)

    net, opt = fresh()
    for _ in range(3):
        opt.zero_grad()
        net(torch.randn(8, 3)).pow(2).mean().backward()
        opt.step()
    save_checkpoint(tmp_path, "regressor", net, {"step": 3}, opt)
    net2, opt2 = fresh()
    net2.load_state_dict(net.state_dict())
    load_optimizer(tmp_path, net2, opt2, 3)
    x = torch.randn(8, 3)
    for n, o in ((net, opt), (net2, opt2)):  # one more identical step from either state
        o.zero_grad()
        n(x).pow(2).mean().backward()
        o.step()
    for a, b in zip(net.parameters(), net2.parameters(), strict=True):
        assert torch.equal(a, b)


def test_unknown_optimizer_is_an_input_error():
    from taskverify.config import TrainConfig
    from taskverify.models.train import make_optimizer

    with pytest.raises(InputError, match="unknown optimizer"):
        make_optimizer(TrainConfig(optimizer="lbfgs"), [], [], 0.1)
