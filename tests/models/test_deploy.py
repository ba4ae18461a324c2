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
