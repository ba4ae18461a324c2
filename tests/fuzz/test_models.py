"""Fuzz targets of the model loaders: ``config.json`` and ``model.safetensors`` of the
detector and regressor checkpoints, and ``estimator.json`` of a model folder."""

from __future__ import annotations

import json
import shutil
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from taskverify.models import load_detector, load_regressor
from taskverify.models.checkpoint import CONFIG_FILE, MODEL_FILE

from .strategies import check_documented, damaged_bytes, dumps, fuzz_settings, mutated

LOADERS = {"detector": load_detector, "regressor": load_regressor}


def _fresh(src, dst):
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    return dst


# Values an architecture field might be set to by a careless or hostile file: huge
# networks must be refused before they are allocated.
ARCH_VALUES = st.sampled_from(
    [0, -1, 1, 3, 10**6, 10**9, 2.5, "zf", "alexnet", "nope", True, None, [], [0.0], [1e9], ["a"]]
)


@st.composite
def checkpoint_config(draw, good: dict):
    """A mutated config.json, with extra weight on the architecture fields."""
    if draw(st.booleans()):
        doc = json.loads(json.dumps(good))
        key = draw(st.sampled_from(sorted(doc["architecture"])))
        doc["architecture"][key] = draw(ARCH_VALUES)
        return doc
    return draw(mutated(good, max_edits=3))


@pytest.mark.parametrize("kind", ["detector", "regressor"])
@fuzz_settings
@given(data=st.data())
def test_checkpoint_config(kind, data, base_checkpoints, scratch):
    root, names = base_checkpoints
    folder = _fresh(root / kind, scratch / kind)
    good = json.loads((root / kind / CONFIG_FILE).read_text())
    p = folder / CONFIG_FILE
    if data.draw(st.integers(0, 4)) == 0:
        p.write_bytes(data.draw(damaged_bytes(json.dumps(good).encode())))
    else:
        p.write_text(dumps(data.draw(checkpoint_config(good))))
    expected = data.draw(st.sampled_from([None, names, names[::-1], ["other/class"]]))
    check_documented(f"{kind} config.json", LOADERS[kind], folder, expected, names=folder)


def _header_edit(blob: bytes, draw) -> bytes:
    """The safetensors file with one entry of its JSON header edited (shapes, dtypes,
    offsets), the data kept."""
    n = struct.unpack("<Q", blob[:8])[0]
    header = json.loads(blob[8 : 8 + n])
    keys = sorted(k for k in header if k != "__metadata__")
    key = draw(st.sampled_from(keys))
    field = draw(st.sampled_from(["shape", "dtype", "data_offsets", "drop", "meta"]))
    if field == "drop":
        del header[key]
    elif field == "meta":
        header["__metadata__"] = draw(
            st.sampled_from([{}, {"step": "7"}, {"format": "x"}, {"step": "0", "format": "?"}])
        )
    else:
        header[key][field] = draw(
            st.sampled_from(
                [[], [0], [1, 2], [10**12, 10**12], "F64", "I8", "BOOL", [0, 10**15], [-1, 4]]
            )
        )
    text = json.dumps(header).encode()
    return struct.pack("<Q", len(text)) + text + blob[8 + n :]


@pytest.mark.parametrize("kind", ["detector", "regressor"])
@fuzz_settings
@given(data=st.data())
def test_checkpoint_weights(kind, data, base_checkpoints, scratch):
    root, names = base_checkpoints
    folder = _fresh(root / kind, scratch / kind)
    blob = (root / kind / MODEL_FILE).read_bytes()
    p = folder / MODEL_FILE
    if data.draw(st.booleans()):
        p.write_bytes(_header_edit(blob, data.draw))
    else:
        p.write_bytes(data.draw(damaged_bytes(blob)))
    model = check_documented(f"{kind} model.safetensors", LOADERS[kind], folder, names, names=p)
    if model is not None:
        assert not model.training


@fuzz_settings
@given(data=st.data())
def test_model_folder_manifest(data, base_checkpoints, scratch):
    from taskverify.status import TaskStatusEstimator

    root, names = base_checkpoints
    folder = scratch / "model"
    if not folder.exists():
        shutil.copytree(root, folder)
    good = json.loads((root / "estimator.json").read_text())
    p = folder / "estimator.json"
    if data.draw(st.integers(0, 3)) == 0:
        p.write_bytes(data.draw(damaged_bytes(json.dumps(good).encode())))
    else:
        edits = st.sampled_from(
            [
                {"tasks": ["../../x"]},
                {"tasks": ["/etc/passwd"]},
                {"tasks": ["toolbox"]},
                {"tasks": []},
                {"class_names": names[:1]},
                {"success_threshold": 2.0},
                {"detection_threshold": -1},
                {"success_hides_object": {"nope": True}},
                {"success_hides_object": {names[0].split("/")[0]: "yes"}},
                {"success_hides_object": [True]},
            ]
        )
        doc = (
            good | data.draw(edits)
            if data.draw(st.booleans())
            else data.draw(mutated(good, max_edits=3))
        )
        p.write_text(dumps(doc))
    check_documented("estimator.json", TaskStatusEstimator.load, folder)


@pytest.fixture(scope="module")
def exported_model(base_checkpoints, tmp_path_factory):
    """The base model folder with an ONNX export of its weights."""
    pytest.importorskip("onnxruntime")
    from taskverify.models.deploy import export_onnx

    root, names = base_checkpoints
    folder = tmp_path_factory.mktemp("exported") / "model"
    shutil.copytree(root, folder)
    export_onnx(folder)
    return folder, names


@fuzz_settings
@given(data=st.data())
def test_onnx_export_manifest(data, exported_model, scratch):
    from taskverify.models.deploy import load_onnx

    root, names = exported_model
    folder = _fresh(root, scratch / "model")
    good = json.loads((root / "onnx" / "export.json").read_text())
    p = folder / "onnx" / "export.json"
    if data.draw(st.integers(0, 3)) == 0:
        p.write_bytes(data.draw(damaged_bytes(json.dumps(good).encode())))
    else:
        edits = st.sampled_from(
            [
                {"class_names": names[:1]},
                {"class_names": "x"},
                {"regressor": good["regressor"] | {"crop_context": 1e300}},
                {"regressor": good["regressor"] | {"square_crop": "yes"}},
                {"regressor": good["regressor"] | {"symmetry_orders": {n: 0 for n in names}}},
                {"detector": good["detector"] | {"weights_sha256": "0" * 64}},
                {"detector": None},
                {"version": 2},
            ]
        )
        doc = (
            good | data.draw(edits)
            if data.draw(st.booleans())
            else data.draw(mutated(good, max_edits=3))
        )
        p.write_text(dumps(doc))
    pair = check_documented("ONNX export.json", load_onnx, folder, names=folder / "onnx")
    if pair is not None:  # it loaded: it must also run
        import numpy as np

        det, reg = pair
        img = np.zeros((32, 40, 3), np.uint8)
        det([img])
        reg(img, np.array([[2.0, 2.0, 20.0, 20.0]]), [names[0]])


@pytest.mark.parametrize("graph", ["detector.onnx", "regressor.onnx"])
@fuzz_settings
@given(data=st.data())
def test_onnx_graph_file(graph, data, exported_model, scratch):
    from taskverify.models.deploy import load_onnx

    root, _ = exported_model
    folder = _fresh(root, scratch / "model")
    p = folder / "onnx" / graph
    p.write_bytes(data.draw(damaged_bytes(p.read_bytes()[:4096])))
    check_documented(f"ONNX {graph}", load_onnx, folder, names=p)
