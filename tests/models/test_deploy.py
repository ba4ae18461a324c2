"""ONNX export and the onnxruntime path: parity with PyTorch, backend choice, stale and broken
exports refused, the `export` verb."""

import numpy as np
import pytest

from taskverify.cli.main import main
from taskverify.config import Config
from taskverify.errors import InputError
from taskverify.geometry import PinholeCamera
from taskverify.models.deploy import check_parity, export_onnx, has_current_export, load_onnx
from taskverify.status import TaskStatusEstimator
from taskverify.synth.backgrounds import procedural_background
from tests.untrained import write_untrained_model

pytest.importorskip("onnxruntime")

QUICK = Config.profile("quick").train
FULL_CAMS = {
    "base": PinholeCamera.look_at("base", [1.0, -0.3, 0.6], [0.6, 0, 0.05]),
    "side": PinholeCamera.look_at("side", [0.7, 0.6, 0.5], [0.6, 0, 0.05]),
}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A model folder of the quick profile's architecture (untrained) and its export."""
    root = tmp_path_factory.mktemp("model")
    write_untrained_model(root, ("insertion", "plier_strip"), train=QUICK, cams=FULL_CAMS)
    export_onnx(root)
    return root


def frames(seed=0, n=2, w=400, h=320):
    rng = np.random.default_rng(seed)
    return [procedural_background(rng, w, h) for _ in range(n)]


def test_parity_on_fixed_inputs(exported):
    # Untrained heads score every class near 1/9: plenty of detections to compare.
    d = check_parity(exported, frames())
    assert d["detections"] >= 10
    assert d["box_px"] < 1e-3
    assert d["position_px"] < 1e-3
    assert d["theta_rad"] < 1e-4


def test_graph_takes_other_image_sizes(exported):
    d = check_parity(exported, frames(1, 1, 640, 480) + frames(2, 1, 200, 160))
    assert d["detections"] >= 5
    assert d["box_px"] < 1e-3


def test_auto_backend_uses_a_current_export(exported, tmp_path):
    assert TaskStatusEstimator.load(exported).backend == "onnx"
    assert TaskStatusEstimator.load(exported, backend="torch").backend == "torch"
    bare = tmp_path / "bare"
    write_untrained_model(bare, ("insertion",), train=QUICK, cams=FULL_CAMS)
    assert TaskStatusEstimator.load(bare).backend == "torch"
    with pytest.raises(InputError, match="export"):
        TaskStatusEstimator.load(bare, backend="onnx")


def test_both_backends_assess_alike(exported):
    a = TaskStatusEstimator.load(exported, backend="torch")
    b = TaskStatusEstimator.load(exported, backend="onnx")
    scene = dict(zip(("base", "side"), frames(3), strict=True))
    sa, sb = a.assess(scene, task="insertion"), b.assess(scene, task="insertion")
    assert sa.status == sb.status
    assert sa.confidence == pytest.approx(sb.confidence, abs=1e-5)
    for cam, pose in sa.object_pose.items():
        assert np.allclose(pose.xy, sb.object_pose[cam].xy, atol=1e-3)


def test_retrained_weights_make_the_export_stale(tmp_path):
    root = tmp_path / "model"
    write_untrained_model(root, ("insertion",), train=QUICK, cams=FULL_CAMS)
    export_onnx(root)
    assert has_current_export(root)
    write_untrained_model(root, ("insertion",), train=QUICK, cams=FULL_CAMS, seed=1)  # retrain
    assert not has_current_export(root)
    assert TaskStatusEstimator.load(root).backend == "torch"
    with pytest.raises(InputError, match=r"export\.json.*other weights"):
        load_onnx(root)


def test_broken_graph_is_an_input_error(tmp_path):
    root = tmp_path / "model"
    write_untrained_model(root, ("insertion",))
    export_onnx(root)
    graph = root / "onnx" / "detector.onnx"
    graph.write_bytes(graph.read_bytes()[:1000])
    with pytest.raises(InputError, match=r"detector\.onnx"):
        TaskStatusEstimator.load(root, backend="onnx")


@pytest.mark.parametrize("names", ["other", "same"])
def test_a_foreign_graph_is_an_input_error(tmp_path, names):
    # a valid ONNX graph that is not the export: refused at load by its inputs and outputs,
    # or, with the same names but another computation, when it runs
    import onnx
    from onnx import TensorProto, helper

    root = tmp_path / "model"
    write_untrained_model(root, ("insertion",))
    export_onnx(root)
    if names == "other":
        x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])
        y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])
        graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y])
    else:  # the detector's names, but every output the image itself
        image = helper.make_tensor_value_info("image", TensorProto.FLOAT, [3, None, None])
        outs = [
            helper.make_tensor_value_info(n, TensorProto.FLOAT, None)
            for n in ("boxes", "labels", "scores")
        ]
        nodes = [
            helper.make_node("Identity", ["image"], [n]) for n in ("boxes", "labels", "scores")
        ]
        graph = helper.make_graph(nodes, "g", [image], outs)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(root / "onnx" / "detector.onnx"))
    if names == "other":
        with pytest.raises(InputError, match=r"detector\.onnx: not a graph taskverify exported"):
            load_onnx(root)
    else:
        det, _ = load_onnx(root)
        with pytest.raises(InputError, match=r"detector\.onnx"):
            det(frames(n=1, w=40, h=32))


def test_interrupted_export_leaves_no_loadable_graph(tmp_path, monkeypatch):
    import torch

    root = tmp_path / "model"
    write_untrained_model(root, ("insertion",))
    export_onnx(root)
    calls = []
    real = torch.onnx.export

    def fail_second(*args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(torch.onnx, "export", fail_second)
    with pytest.raises(KeyboardInterrupt):
        export_onnx(root)
    assert not has_current_export(root)  # the new detector graph is not paired with the old
    assert not list((root / "onnx").glob("*.tmp"))
    monkeypatch.setattr(torch.onnx, "export", real)
    export_onnx(root)
    assert has_current_export(root)


def test_export_verb(tmp_path, capsys):
    root = tmp_path / "model"
    write_untrained_model(root, ("insertion",))
    assert main(["export", str(root), "--onnx", "--check"]) == 0
    out = capsys.readouterr().out
    assert "detector.onnx" in out and "boxes within" in out
    assert main(["export", str(root)]) == 2
    assert main(["export", str(tmp_path / "missing"), "--onnx"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "missing" in err[-1]


def test_onnx_frames_of_one_size_are_one_batch():
    from taskverify.models.deploy import onnx_frames

    a, b = frames(4)
    batch = onnx_frames([a, b])
    assert batch.shape == (2, 3, 320, 400) and batch.dtype == np.float32
    assert batch.flags.c_contiguous and batch[1].flags.c_contiguous
    ref = np.ascontiguousarray(b.transpose(2, 0, 1), dtype=np.float32) / np.float32(255)
    np.testing.assert_array_equal(batch[1], ref)
    mixed = onnx_frames([a, frames(5, 1, 200, 160)[0]])
    assert [x.shape for x in mixed] == [(3, 320, 400), (3, 160, 200)]
    assert all(x.flags.c_contiguous for x in mixed)


def test_the_onnx_regressor_takes_every_cameras_boxes_in_one_run(exported):
    from taskverify.models import load_regressor
    from taskverify.models.deploy import onnx_frames
    from taskverify.models.detector import frame_tensors
    from taskverify.models.regressor import regress_frames

    _, reg = load_onnx(exported)
    a, b = frames(6)
    boxes = np.array([[40, 30, 140, 130], [200, 100, 260, 220], [10, 200, 390, 310]], np.float32)
    index, labels = np.array([1, 0, 1]), np.array([1, 2, 4])
    runs = []
    real = reg.session.run
    reg.session.run = lambda outputs, feeds: (
        runs.append(len(feeds["boxes"])) or real(outputs, feeds)
    )
    batched = reg.poses(onnx_frames([a, b]), index, boxes, labels)
    assert runs == [3]
    each = np.concatenate(
        [reg(b, boxes[:1], labels[:1]), reg(a, boxes[1:2], labels[1:2]), reg(b, boxes[2:], [4])]
    )
    np.testing.assert_allclose(batched, each, atol=1e-5)
    # frames of two sizes: a run per size, the poses in the order of the boxes
    c = frames(7, 1, 640, 480)[0]
    mixed = reg.poses(onnx_frames([a, c]), index, boxes, labels)
    np.testing.assert_allclose(mixed[1], batched[1], atol=1e-5)
    np.testing.assert_allclose(mixed[[0, 2]], reg(c, boxes[[0, 2]], [1, 4]), atol=1e-5)
    # and as the PyTorch path
    torch_reg = load_regressor(exported / "regressor", reg.class_names)
    ours = regress_frames(torch_reg, frame_tensors([a, b]), index, boxes, labels)
    np.testing.assert_allclose(batched[:, :2], ours[:, :2], atol=1e-3)


def test_the_onnx_detector_types_the_detections_it_names(exported):
    from taskverify.models.deploy import onnx_frames
    from taskverify.models.detector import class_roles
    from taskverify.tasks import load_task

    det, _ = load_onnx(exported)
    roles = class_roles(det.class_names, [load_task("insertion"), load_task("plier_strip")])
    imgs = frames(8)
    named = det(imgs, score_threshold=0.1)
    typed = det.detect_frames(onnx_frames(imgs), roles, score_threshold=0.1)
    assert [len(d) for d in typed] == [len(d) for d in named] and len(typed[0]) > 0
    for ds, ns in zip(typed, named, strict=True):
        for d, n in zip(ds, ns, strict=True):
            assert (d.task, d.score) == (n["task"], n["score"])
            np.testing.assert_array_equal(d.box, n["box"])


def test_an_export_of_another_version_is_refused_with_the_remedy(tmp_path):
    import json

    root = tmp_path / "model"
    write_untrained_model(root, ("insertion",))
    export_onnx(root)
    meta = root / "onnx" / "export.json"
    meta.write_text(json.dumps(json.loads(meta.read_text()) | {"version": 1}))
    assert not has_current_export(root)
    with pytest.raises(InputError, match=r"version 1 .*taskverify export MODEL_DIR --onnx"):
        load_onnx(root)
