import numpy as np
import pytest
import torch

from taskverify.config import TrainConfig
from taskverify.errors import InputError
from taskverify.models.backbones import SmallBackbone, ZFBackbone
from taskverify.models.detector import (
    FastTrainRoIAlign,
    RoIPool,
    anchor_sizes,
    build_detector,
    detect,
    detector_class_names,
    separable_roi_align,
)
from taskverify.tasks import load_task

CLASSES = ["a/object", "a/target", "a/success"]
CFG = TrainConfig(
    detector_min_size=64,
    detector_max_size=80,
    detector_rois_per_image=32,
    detector_rpn_pre_nms=200,
    detector_rpn_post_nms=100,
)


def _scene():
    """A fixed 64 x 80 scene: grey noise with a red bar and a blue block, and their boxes."""
    rng = np.random.default_rng(0)
    img = rng.integers(90, 140, size=(64, 80, 3)).astype(np.uint8)
    img[10:22, 8:40] = (220, 30, 30)
    img[34:58, 44:70] = (30, 40, 210)
    boxes = torch.tensor([[8.0, 10.0, 39.0, 21.0], [44.0, 34.0, 69.0, 57.0]])
    return img, {"boxes": boxes, "labels": torch.tensor([1, 2])}


def _tensor(img):
    return torch.from_numpy(img).permute(2, 0, 1).float() / 255


def test_class_names_of_the_builtin_tasks():
    specs = [load_task(n) for n in ("insertion", "toolbox", "plier_strip")]
    names = detector_class_names(specs)
    assert names == [
        "insertion/peg",
        "insertion/hole",
        "insertion/peg_in_hole",
        "toolbox/toolbox_part",
        "toolbox/toolbox_closed",
        "plier_strip/plier",
        "plier_strip/strip",
        "plier_strip/plier_on_strip",
    ]
    with pytest.raises(InputError, match="duplicate"):
        detector_class_names([specs[0], specs[0]])


@pytest.mark.parametrize(
    ("backbone", "stride"),
    [(SmallBackbone(), 8), (SmallBackbone(strides=(2, 2, 2, 1, 2, 1)), 16), (ZFBackbone(), 16)],
)
def test_backbone_strides(backbone, stride):
    out = backbone(torch.zeros(1, 3, 160, 208))
    assert out.shape == (1, backbone.out_channels, 160 // stride, 208 // stride)


def test_anchor_sizes_follow_the_internal_resolution():
    cfg = TrainConfig(detector_min_size=160, detector_object_sizes=(16.0, 200.0))
    assert anchor_sizes(cfg) == (8.0, 100.0)  # images of 320 rows are halved


def test_roi_pool_matches_torchvision_roi_pool():
    from torchvision.ops import roi_pool

    feats = torch.randn(2, 4, 5, 6)
    boxes = [torch.tensor([[0.0, 0.0, 40.0, 30.0]]), torch.tensor([[16.0, 16.0, 90.0, 70.0]])]
    out = RoIPool(3)({"0": feats}, boxes, [(80, 96), (80, 96)])
    torch.testing.assert_close(out, roi_pool(feats, boxes, 3, 1 / 16))


def _roi_boxes(gen: torch.Generator) -> list[torch.Tensor]:
    """Boxes on a 160 x 200 image, with the cases torchvision's kernel treats specially."""
    boxes = []
    for _ in range(3):
        xy = torch.rand(20, 2, generator=gen) * torch.tensor([200.0, 160.0]) - 10.0
        wh = torch.rand(20, 2, generator=gen) * 120.0 + 0.2
        boxes.append(torch.cat([xy, xy + wh], 1))
    boxes[0][0] = torch.tensor([195.0, 150.0, 260.0, 200.0])  # past the last cell: clamped
    boxes[0][1] = torch.tensor([-30.0, -30.0, -12.0, -14.0])  # wholly outside: zeros
    boxes[0][2] = torch.tensor([10.0, 10.0, 10.2, 10.3])  # below a cell: widened to one
    boxes[1] = boxes[1][:0]  # an image without RoIs
    return boxes


@pytest.mark.parametrize(("output_size", "sampling_ratio"), [(7, 2), (3, 1), (6, 3)])
def test_separable_roi_align_matches_torchvision(output_size, sampling_ratio):
    from torchvision.ops import roi_align

    gen = torch.Generator().manual_seed(0)
    feats = torch.randn(3, 5, 20, 25, generator=gen, dtype=torch.float64).requires_grad_()
    boxes = _roi_boxes(gen)
    boxes = [b.double() for b in boxes]
    want = roi_align(feats, boxes, output_size, 1 / 8, sampling_ratio)
    got = separable_roi_align(feats, boxes, output_size, 1 / 8, sampling_ratio)
    torch.testing.assert_close(got, want)
    assert got[1].abs().sum() == 0  # the box outside the map
    grad = torch.randn(want.shape, generator=gen, dtype=torch.float64)
    (g_want,) = torch.autograd.grad(want, feats, grad)
    (g_got,) = torch.autograd.grad(got, feats, grad)
    torch.testing.assert_close(g_got, g_want)


def test_fast_roi_align_is_torchvisions_in_evaluation(monkeypatch):
    import taskverify.models.detector as det

    gen = torch.Generator().manual_seed(1)
    feats = {"0": torch.randn(3, 4, 20, 25, generator=gen)}
    boxes = _roi_boxes(gen)
    pool = FastTrainRoIAlign(7)
    calls = []
    monkeypatch.setattr(
        det, "separable_roi_align", lambda *a: calls.append(1) or separable_roi_align(*a)
    )
    trained = pool.train()(feats, boxes, [(160, 200)] * 3)
    evaluated = pool.eval()(feats, boxes, [(160, 200)] * 3)
    assert len(calls) == 1  # the separable products in training only
    torch.testing.assert_close(trained, evaluated, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="sampling_ratio"):
        separable_roi_align(feats["0"], boxes, 7, 1 / 8, 0)


def test_injected_parts_are_used():
    backbone = SmallBackbone(widths=(8, 8, 8, 8, 16, 16))
    model = build_detector(CLASSES, CFG, backbone=backbone)
    assert model.backbone is backbone
    assert model.roi_heads.box_predictor.cls_score.out_features == 4  # 3 classes + background
    with pytest.raises(InputError, match="unique"):
        build_detector(["x", "x"], CFG)


def test_golden_losses_on_a_fixed_input():
    # Golden values, as detectron2 pins its R-CNN losses: computed once with this code
    # (torch 2.14.1 CPU, torchvision 0.29.1) by running exactly the lines below and
    # printing the loss dict. They move when the detector's construction, initialisation
    # or torchvision's loss code changes; a change there must update them deliberately.
    torch.manual_seed(0)
    model = build_detector(CLASSES, CFG)
    img, target = _scene()
    model.train()
    torch.manual_seed(1)
    losses = model([_tensor(img)], [target])
    got = {k: float(v.detach()) for k, v in losses.items()}
    expected = {
        "loss_classifier": GOLDEN[0],
        "loss_box_reg": GOLDEN[1],
        "loss_objectness": GOLDEN[2],
        "loss_rpn_box_reg": GOLDEN[3],
    }
    assert got == pytest.approx(expected, rel=1e-3, abs=1e-5)


# Printed by the lines of the test above on 2026-12-13 (same with 1 or 2 threads), with
# He fan-in initialised heads, the stride-8 small backbone of widths (16, 32, 48, 64, 96,
# 96) and RoI-align pooling. The objectness starts at ln(2) = 0.693 (RPN logits near 0);
# the box term is the smooth-L1 of the sampled positive RoIs' offsets (bbox_pred ~ N(0,
# 0.001) predicts ~0).
GOLDEN = (1.4892752170562744, 0.13118579983711243, 0.6946842670440674, 0.002682015299797058)


def test_a_few_steps_reduce_the_loss():
    torch.manual_seed(0)
    model = build_detector(CLASSES, CFG)
    img, target = _scene()
    opt = torch.optim.SGD(model.parameters(), lr=0.01, momentum=0.9)
    totals = []
    for step in range(20):
        torch.manual_seed(step)
        loss = sum(model([_tensor(img)], [target]).values())
        opt.zero_grad()
        loss.backward()
        opt.step()
        totals.append(float(loss.detach()))
    assert np.mean(totals[-3:]) < 0.7 * np.mean(totals[:3]), totals


def test_detect_returns_named_boxes():
    torch.manual_seed(0)
    model = build_detector(CLASSES, CFG)
    img, _ = _scene()
    out = detect(model, [img, img], score_threshold=0.0)
    assert len(out) == 2 and len(out[0]) > 0
    d = out[0][0]
    assert d["class_name"] in CLASSES and d["task"] == "a"
    assert d["class_name"] == f"{d['task']}/{d['name']}" == CLASSES[d["label"] - 1]
    assert d["box"].shape == (4,) and 0.0 <= d["score"] <= 1.0
    assert [x["score"] for x in out[0]] == sorted((x["score"] for x in out[0]), reverse=True)
    assert model.training  # detect restores the mode it found
    with pytest.raises(InputError, match=r"images\[0\]: expected dtype uint8"):
        detect(model, [img.astype(np.float32)])


def test_class_roles_say_each_labels_task_and_role():
    from taskverify.models.detector import class_roles
    from taskverify.types import Role

    specs = [load_task("insertion"), load_task("toolbox")]
    names = detector_class_names(specs)
    roles = class_roles(names, specs)
    assert roles[:3] == [
        ("insertion", Role.OBJECT),
        ("insertion", Role.TARGET),
        ("insertion", Role.SUCCESS),
    ]
    # the toolbox's object and target are one class: its object (told apart per camera)
    assert roles[3:] == [("toolbox", Role.OBJECT), ("toolbox", Role.SUCCESS)]
    assert class_roles(names[::-1], specs) == roles[::-1]  # by name, not by position
    with pytest.raises(InputError, match="none of the tasks"):
        class_roles([*names, "welding/torch"], specs)


def test_detect_frames_types_what_detect_names():
    from types import SimpleNamespace

    from taskverify.models.detector import class_roles, detect_frames, frame_tensors
    from taskverify.types import Detection

    torch.manual_seed(0)
    model = build_detector(CLASSES, CFG)
    spec = SimpleNamespace(
        name="a", merged=False, classes={r: r for r in ("object", "target", "success")}
    )
    img, _ = _scene()
    named = detect(model, [img, img[::-1].copy()], score_threshold=0.1)
    typed = detect_frames(
        model, frame_tensors([img, img[::-1].copy()]), class_roles(CLASSES, [spec]), 0.1
    )
    assert [len(d) for d in typed] == [len(d) for d in named] and len(typed[0]) > 0
    for ds, ns in zip(typed, named, strict=True):
        for d, n in zip(ds, ns, strict=True):
            assert isinstance(d, Detection) and d.task == n["task"] == "a"
            assert d.label == n["name"] and d.score == n["score"]
            np.testing.assert_array_equal(d.box, n["box"])
    assert model.training  # restores the mode it found, as detect does
