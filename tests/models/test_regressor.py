import dataclasses
import math

import numpy as np
import pytest
import torch

from taskverify.config import TrainConfig
from taskverify.errors import InputError
from taskverify.models.losses import pose_loss
from taskverify.models.regressor import (
    PoseRegressor,
    add_poses,
    build_regressor,
    class_symmetry_orders,
    crop_boxes,
    encode_pose,
    jitter_boxes,
    predict_poses,
)
from taskverify.tasks import load_task

CLASSES = ["a/peg", "a/hole", "b/plier"]
ORDERS = {"a/peg": 2, "a/hole": 2, "b/plier": 1}
CFG = TrainConfig(regressor_crop=32, regressor_head_dim=64)


def test_symmetry_orders_from_the_builtin_specs():
    specs = [load_task(n) for n in ("insertion", "toolbox", "plier_strip")]
    orders = class_symmetry_orders(specs)
    assert orders["insertion/peg"] == 2 and orders["toolbox/toolbox_closed"] == 2
    assert orders["plier_strip/plier"] == 1 and len(orders) == 8


def test_crop_follows_the_pixel_centre_convention():
    img = torch.arange(3 * 20 * 30, dtype=torch.float32).view(3, 20, 30)
    # Pixels 10..17 (x) and 5..12 (y) span the box whose edges are half a pixel outside.
    crop = crop_boxes(img, torch.tensor([[9.5, 4.5, 17.5, 12.5]]), 8)
    torch.testing.assert_close(crop[0], img[:, 5:13, 10:18])
    # A box twice as large, resized to 8: each output pixel averages a 2 x 2 block.
    crop = crop_boxes(img, torch.tensor([[9.5, 3.5, 25.5, 19.5]]), 8)
    ref = img[:, 4:20, 10:26].reshape(3, 8, 2, 8, 2).mean(dim=(2, 4))
    torch.testing.assert_close(crop[0], ref)


def test_crop_windows_keep_the_aspect_of_what_is_inside():
    from taskverify.models.regressor import crop_windows

    boxes = torch.tensor([[10.0, 20.0, 30.0, 80.0], [0.0, 0.0, 50.0, 10.0]])
    win = crop_windows(boxes, square=True, context=0.1)
    size = win[:, 2:] - win[:, :2]
    torch.testing.assert_close(size[:, 0], size[:, 1])  # square
    torch.testing.assert_close(size[:, 0], torch.tensor([66.0, 55.0]))  # longer side x 1.1
    torch.testing.assert_close((win[:, :2] + win[:, 2:]) / 2, (boxes[:, :2] + boxes[:, 2:]) / 2)
    torch.testing.assert_close(crop_windows(boxes, square=False, context=0.0), boxes)
    # A vertical and a horizontal bar filling their boxes give different square crops
    # (stretched to a square, both would be a uniform patch).
    img = torch.zeros(1, 100, 100)
    img[:, 20:80, 45:55] = 1.0
    vertical = crop_boxes(img, crop_windows(torch.tensor([[44.5, 19.5, 54.5, 79.5]])), 16)
    img = img.transpose(1, 2).contiguous()
    horizontal = crop_boxes(img, crop_windows(torch.tensor([[19.5, 44.5, 79.5, 54.5]])), 16)
    torch.testing.assert_close(vertical[0, 0].T, horizontal[0, 0])
    assert vertical[0, 0, :, 8].mean() > 0.8 and vertical[0, 0, 8, :].mean() < 0.4


def test_jitter_boxes_shift_and_scale_within_bounds():
    boxes = np.array([[40.0, 30.0, 60.0, 70.0]] * 2000)
    out = jitter_boxes(boxes, np.random.default_rng(0), 0.15, 0.2, (400, 320))
    ctr = (out[:, :2] + out[:, 2:]) / 2
    size = out[:, 2:] - out[:, :2]
    assert np.all(np.abs(ctr[:, 0] - 50) <= 0.15 * 20 + 1e-4)
    assert np.all(np.abs(ctr[:, 1] - 50) <= 0.15 * 40 + 1e-4)
    assert np.all(size[:, 0] / 20 <= 1.2 + 1e-5) and np.all(size[:, 0] / 20 >= 1 / 1.2 - 1e-5)
    assert np.std(ctr[:, 0]) > 1.0  # really jittered
    same = jitter_boxes(boxes, np.random.default_rng(0), 0.15, 0.2, (400, 320))
    np.testing.assert_array_equal(same, out)  # a function of the generator's state
    edge = jitter_boxes(
        np.array([[0.0, 0.0, 10.0, 10.0]]), np.random.default_rng(1), 0.5, 0.5, (20, 20)
    )
    assert np.all(edge >= 0) and np.all(edge <= 19)


@pytest.mark.parametrize("backbone", ["small", "alexnet"])
def test_forward_shapes_and_class_input(backbone):
    crop = 227 if backbone == "alexnet" else 32
    cfg = TrainConfig(regressor_backbone=backbone, regressor_crop=crop, regressor_head_dim=64)
    torch.manual_seed(0)
    model = build_regressor(CLASSES, ORDERS, cfg).eval()
    crops = torch.rand(2, 3, crop, crop)
    out = model(crops, torch.tensor([1, 3]))
    assert out.shape == (2, 4)
    # the class one-hot enters the fully connected layers: another class, another output
    assert not torch.allclose(out, model(crops, torch.tensor([2, 2])))


def test_missing_symmetry_order_is_an_input_error():
    with pytest.raises(InputError, match="no symmetry order"):
        build_regressor(CLASSES, {"a/peg": 2}, CFG)
    with pytest.raises(InputError, match="unknown regressor backbone"):
        build_regressor(CLASSES, ORDERS, TrainConfig(regressor_backbone="vgg"))


def test_a_few_steps_reduce_the_loss():
    torch.manual_seed(0)
    model = build_regressor(CLASSES, ORDERS, CFG)
    gen = torch.Generator().manual_seed(1)
    crops = torch.rand(8, 3, 32, 32, generator=gen)
    labels = torch.tensor([1, 2, 3, 1, 2, 3, 1, 3])
    boxes = torch.tensor([[10.0, 10.0, 40.0, 30.0]]).repeat(8, 1)
    centers = boxes[:, :2] + torch.rand(8, 2, generator=gen) * 20
    thetas = (torch.rand(8, generator=gen) - 0.5) * math.pi
    orders = model.label_orders(labels)
    offset, _ = encode_pose(boxes, centers, thetas, orders)
    opt = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9)
    losses = []
    for _ in range(15):
        raw = model(crops, labels)
        loss, _ = pose_loss(raw[:, :2], offset, raw[:, 2:], thetas, orders)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.5 * losses[0], losses


def test_predict_poses_decodes_into_the_image():
    torch.manual_seed(0)
    model = build_regressor(
        CLASSES, ORDERS, dataclasses.replace(CFG, regressor_mirror_average=False)
    )
    with torch.no_grad():  # make the network output exactly (u, v, c, s) = (0.25, -0.5, 0, 1)
        last = model.head[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([0.25, -0.5, 0.0, 1.0]))
    img = np.zeros((64, 80, 3), np.uint8)
    boxes = np.array([[10.0, 20.0, 30.0, 60.0], [0.0, 0.0, 8.0, 8.0]])
    poses = predict_poses(model, img, boxes, ["a/peg", 3])
    # centre = box centre + offset * window side (the longer side x 1.1); theta = atan2(1, 0) / n
    np.testing.assert_allclose(poses[0], [20 + 0.25 * 44, 40 - 0.5 * 44, math.pi / 4], atol=1e-5)
    np.testing.assert_allclose(poses[1], [4 + 0.25 * 8.8, 4 - 0.5 * 8.8, math.pi / 2], atol=1e-5)
    assert predict_poses(model, img, np.zeros((0, 4)), []).shape == (0, 3)
    with pytest.raises(InputError, match="unknown class"):
        predict_poses(model, img, boxes[:1], ["z/nothing"])
    dets = [[{"box": boxes[0], "class_name": "a/hole", "score": 0.9}]]
    out = add_poses(model, [img], dets)
    assert out[0][0]["pose"] == pytest.approx(tuple(poses[0]), abs=1e-5)
    assert out[0][0]["score"] == 0.9


def _turning_bias(model, u=0.25, c=0.6, s=0.8):
    """Make ``model`` output the same (u, v, c, s) whatever it sees."""
    with torch.no_grad():
        last = model.head[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([u, -0.5, c, s]))


@pytest.mark.parametrize("label,order", [(1, 2), (3, 1)])
def test_mirror_averaging_cancels_what_the_network_does_alike_to_both_mirror_images(label, order):
    torch.manual_seed(0)
    model = build_regressor(CLASSES, ORDERS, CFG).eval()
    assert model.mirror_average  # the default
    crops = torch.rand(3, 3, 32, 32)
    labels = torch.full((3,), label)
    # A network that answers the same offset and angle for any crop has a bias, not a view:
    # averaged with its mirror image the sideways offset goes, and the angle lands on the
    # mirror's axes (theta = pi / 2 for a directed part, 0 or pi / 2 for a 2-fold one)
    _turning_bias(model)
    raw = model(crops, labels)
    assert torch.allclose(raw[:, 0], torch.zeros(3), atol=1e-6)
    assert torch.allclose(raw[:, 1], torch.full((3,), -0.5), atol=1e-6)
    theta = torch.atan2(raw[:, 3], raw[:, 2]) / order
    mirrored = PoseRegressor.mirror_back(raw, torch.full((3,), order))
    assert torch.allclose(mirrored, raw, atol=1e-6)  # the average is its own mirror image
    assert torch.allclose(torch.cos(order * (math.pi - theta)), torch.cos(order * theta), atol=1e-5)
    # A trained network's answer for a crop and for its mirror: mirror_back undoes a mirror
    torch.manual_seed(1)
    net = build_regressor(CLASSES, ORDERS, CFG).eval()
    out, out_flipped = net(crops, labels), net(crops.flip(-1), labels)
    assert torch.allclose(
        PoseRegressor.mirror_back(out_flipped, torch.full((3,), order)), out, atol=1e-5
    )
    net.mirror_average = False
    plain, plain_flipped = net(crops, labels), net(crops.flip(-1), labels)
    orders = torch.full((3,), order)
    assert torch.allclose(out, 0.5 * (plain + PoseRegressor.mirror_back(plain_flipped, orders)))
    net.train()
    assert torch.allclose(net(crops, labels), plain)  # training sees the crops as given


def test_training_crops_are_mirrored_with_their_poses():
    from taskverify.models.regressor_training import _pose_objects, _RegressorBatch
    from taskverify.models.toy import ToySamples

    src = ToySamples(6, seed=3)
    model = build_regressor(list(src.class_names), {c: 1 for c in src.class_names}, CFG)
    plain = _RegressorBatch(src, 32, 0.1, 0.1, None, model.windows, hflip=False)
    flip = _RegressorBatch(src, 32, 0.1, 0.1, None, model.windows, hflip=True)
    flipped = 0
    for i in range(6):
        sample = src[i]
        for k in _pose_objects(sample, None):
            a = plain.item(sample, int(k), np.random.default_rng([i, int(k)]))
            b = flip.item(sample, int(k), np.random.default_rng([i, int(k)]))
            assert torch.equal(a[2], b[2])  # the same jittered window
            if torch.equal(a[0], b[0]):
                assert torch.equal(a[3], b[3]) and a[4] == b[4]
                continue
            flipped += 1
            assert torch.allclose(b[0], a[0].flip(-1))
            win = a[2]
            assert torch.allclose(b[3], torch.stack([win[0] + win[2] - a[3][0], a[3][1]]))
            assert math.cos(b[4]) == pytest.approx(-math.cos(a[4]))
            assert math.sin(b[4]) == pytest.approx(math.sin(a[4]))
    assert flipped >= 2


def test_regress_frames_takes_every_frames_boxes_in_one_forward_as_predict_poses_does_each():
    from taskverify.models.detector import frame_tensors
    from taskverify.models.regressor import regress_frames

    torch.manual_seed(0)
    model = build_regressor(CLASSES, ORDERS, CFG)
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (64, 80, 3), dtype=np.uint8)
    b = rng.integers(0, 256, (48, 60, 3), dtype=np.uint8)  # frames need not share a size
    boxes = np.array([[10, 12, 40, 50], [5, 5, 30, 20], [20, 8, 50, 40]], np.float32)
    index, labels = np.array([1, 0, 0]), [3, 1, 2]
    calls = []
    model.register_forward_hook(lambda m, args, out: calls.append(len(args[0])))
    poses = regress_frames(model, frame_tensors([a, b]), index, boxes, labels)
    assert calls == [3]  # one forward for the boxes of both frames
    each = np.concatenate(
        [predict_poses(model, b, boxes[:1], labels[:1]), predict_poses(model, a, boxes[1:], [1, 2])]
    )
    np.testing.assert_allclose(poses, each, atol=1e-4)
    empty = np.zeros((0, 4), np.float32)
    assert regress_frames(model, frame_tensors([a]), np.zeros(0, int), empty, []).shape == (0, 3)
