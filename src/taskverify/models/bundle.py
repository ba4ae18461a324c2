"""The model folder: everything :class:`TaskStatusEstimator` needs, in one place.

::

    MODEL_DIR/estimator.json        version, tasks, classes, thresholds, which tasks'
                                    success hides the object, what judges success
                                    (``success_source``: "detector" or "verifier")
    MODEL_DIR/detector/             Faster R-CNN checkpoint (safetensors + config.json)
    MODEL_DIR/regressor/            pose regressor checkpoint
    MODEL_DIR/verifier/             success verifier (model.safetensors + verifier.json)
    MODEL_DIR/tasks/<task>.toml     the task specs it was trained for
    MODEL_DIR/cameras/<task>.json   the calibration of the cameras (cameras.json format)
    MODEL_DIR/promp/<task>.npz      the ProMP of the object's position relative to the target

Only safetensors, JSON, TOML and ``.npz`` without pickles are read.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from taskverify.dataset import read_json, write_cameras, write_json
from taskverify.dataset.io import atomic_path
from taskverify.errors import InputError
from taskverify.geometry import PinholeCamera
from taskverify.motion import ProMP
from taskverify.tasks import TaskSpec
from taskverify.tasks.spec import NAME_PATTERN

BUNDLE_VERSION = 1
MANIFEST = "estimator.json"


def write_bundle(
    model_dir: str | os.PathLike,
    specs: list[TaskSpec],
    cameras: Mapping[str, Mapping[str, PinholeCamera]],
    promps: Mapping[str, ProMP],
    class_names: list[str],
    success_threshold: float,
    detection_threshold: float,
    extra: dict[str, Any] | None = None,
) -> None:
    """Write the specs, cameras, ProMPs and manifest beside the two checkpoints."""
    root = Path(model_dir)
    for spec in specs:
        with atomic_path(root / "tasks" / f"{spec.name}.toml") as tmp:
            shutil.copyfile(spec.source, tmp)
        write_cameras(root / "cameras" / f"{spec.name}.json", cameras[spec.name])
        if spec.name in promps:
            (root / "promp").mkdir(parents=True, exist_ok=True)
            promps[spec.name].save(root / "promp" / f"{spec.name}.npz")
    write_json(
        root / MANIFEST,
        {
            "version": BUNDLE_VERSION,
            "tasks": [s.name for s in specs],
            "class_names": list(class_names),
            "success_threshold": float(success_threshold),
            "detection_threshold": float(detection_threshold),
            **(extra or {}),
        },
    )


def read_manifest(model_dir: str | os.PathLike) -> dict[str, Any]:
    """Validate ``estimator.json``; a missing or foreign model folder raises InputError."""
    root = Path(model_dir)
    if not root.is_dir():
        raise InputError(root, "model folder not found")
    path = root / MANIFEST
    if not path.is_file():
        raise InputError(
            path, "missing: not a taskverify model folder (run `taskverify train` first)"
        )
    doc = read_json(path)
    if not isinstance(doc, dict) or doc.get("version") != BUNDLE_VERSION:
        raise InputError(
            path,
            f"unsupported model version {doc.get('version') if isinstance(doc, dict) else doc!r}",
            "version",
        )
    for key, kind in (
        ("tasks", list),
        ("class_names", list),
        ("success_threshold", float),
        ("detection_threshold", float),
    ):
        if not isinstance(doc.get(key), kind | int if kind is float else kind):
            raise InputError(path, f"missing or not a {kind.__name__}", key)
    if not doc["tasks"]:
        raise InputError(path, "lists no task", "tasks")
    for i, t in enumerate(doc["tasks"]):
        # task names become file names (tasks/<name>.toml): plain names only
        if not (isinstance(t, str) and NAME_PATTERN.fullmatch(t)):
            raise InputError(path, f"expected a plain task name, got {t!r}", f"tasks[{i}]")
    if not all(isinstance(c, str) for c in doc["class_names"]) or not doc["class_names"]:
        raise InputError(path, "expected a list of class names", "class_names")
    for key in ("success_threshold", "detection_threshold"):
        v = doc[key]
        if isinstance(v, bool) or not 0.0 <= v <= 1.0:
            raise InputError(path, f"expected a number in [0, 1], got {v!r}", key)
    hides = doc.setdefault("success_hides_object", {})  # absent in older folders: none
    if not isinstance(hides, dict) or not all(
        t in doc["tasks"] and isinstance(v, bool) for t, v in hides.items()
    ):
        raise InputError(
            path, f"expected task name -> true/false, got {hides!r}", "success_hides_object"
        )
    return doc
