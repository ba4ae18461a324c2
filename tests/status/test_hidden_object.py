"""Which tasks' finished state hides the object: measured on the success captures, kept in
the model folder's manifest."""

import json

import numpy as np
import pytest

from taskverify.dataset import EpisodeWriter, Workspace
from taskverify.errors import InputError
from taskverify.models.bundle import read_manifest
from taskverify.status import hidden_object
from taskverify.tasks import load_task


def _capture(ws: Workspace, task: str, instance: str, shades: list[int]) -> None:
    folder = ws.recordings(task) / "success" / f"{instance}-same-00"
    with EpisodeWriter(
        folder, task=task, instance=instance, split="learned", kind="success", cameras=["base"]
    ) as w:
        for i, shade in enumerate(shades):
            w.add_frame(float(i), {"base": np.full((32, 40, 3), shade, np.uint8)})


def test_success_object_scores_are_medians_over_the_captures(tmp_path, monkeypatch):
    ws = Workspace(tmp_path)
    _capture(ws, "insertion", "a", [10, 20, 30])
    _capture(ws, "insertion", "b", [40])
    _capture(ws, "toolbox", "a", [50])  # merged classes: left out
    specs = [load_task(t) for t in ("insertion", "toolbox", "plier_strip")]  # plier: none

    def fake_detect(model, images, score_threshold, batch_size):
        # the object's score is the image's grey level / 100, beside a confident success
        return [
            [
                {"class_name": "insertion/peg", "score": float(im[0, 0, 0]) / 100},
                {"class_name": "insertion/peg_in_hole", "score": 0.9},
            ]
            for im in images
        ]

    import taskverify.models

    monkeypatch.setattr(taskverify.models, "detect", fake_detect)
    scores = hidden_object.success_object_scores(object(), ws, specs, batch=3)
    assert scores == {"insertion": pytest.approx(0.25)}  # median of 0.1, 0.2, 0.3, 0.4


def _manifest(tmp_path, **extra):
    doc = {
        "version": 1,
        "tasks": ["insertion"],
        "class_names": ["insertion/peg", "insertion/hole", "insertion/peg_in_hole"],
        "success_threshold": 0.5,
        "detection_threshold": 0.3,
        **extra,
    }
    (tmp_path / "estimator.json").write_text(json.dumps(doc))
    return tmp_path


def test_manifest_hidden_object_flags(tmp_path):
    assert read_manifest(_manifest(tmp_path))["success_hides_object"] == {}  # older folders
    doc = read_manifest(_manifest(tmp_path, success_hides_object={"insertion": True}))
    assert doc["success_hides_object"] == {"insertion": True}
    for bad in ({"toolbox": True}, {"insertion": 1}, [True]):
        with pytest.raises(InputError, match="success_hides_object"):
            read_manifest(_manifest(tmp_path, success_hides_object=bad))
