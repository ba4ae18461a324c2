"""An estimator's parts from a model folder written by ``taskverify train``.

:func:`estimator_parts` reads and checks the folder (its manifest, specs, cameras, ProMPs)
and builds the networks of the chosen backend, as the keyword arguments of
:class:`~taskverify.status.estimator.TaskStatusEstimator`; its ``load`` documents the
options. Kept apart from the estimator so that the estimator holds only what assesses a
frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from taskverify.dataset import read_cameras
from taskverify.errors import InputError
from taskverify.models.bundle import read_manifest
from taskverify.motion import ProMP
from taskverify.tasks import category_names, load_task

BACKENDS = ("auto", "torch", "onnx")
SUCCESS_SOURCES = ("verifier", "detector")


def estimator_parts(
    root: Path, device: str = "cpu", backend: str = "auto", success_source: str | None = None
) -> tuple[dict[str, Any], str]:
    """The constructor's keyword arguments for the model folder ``root``, and the backend
    taken (``"torch"`` or ``"onnx"``); see :meth:`TaskStatusEstimator.load
    <taskverify.status.estimator.TaskStatusEstimator.load>` for the options and errors."""
    man = read_manifest(root)
    names = man["class_names"]
    if backend not in BACKENDS:
        raise InputError(None, f"unknown backend {backend!r}; known: {BACKENDS}", "backend")
    export = None  # export.json, when the onnx backend is taken
    if backend == "auto":
        from taskverify.models.deploy import current_export

        if str(device).split(":")[0] == "cpu":
            export = current_export(root)
        backend = "torch" if export is None else "onnx"
    specs = {t: load_task(root / "tasks" / f"{t}.toml") for t in man["tasks"]}
    for t, spec in specs.items():
        if spec.name != t:
            raise InputError(root / "tasks" / f"{t}.toml", f"holds task {spec.name!r}, not {t!r}")
    if category_names(list(specs.values())) != list(names):
        raise InputError(
            root / "estimator.json",
            f"class_names {names} are not those of its tasks' specs",
            "class_names",
        )
    cams = {t: read_cameras(root / "cameras" / f"{t}.json") for t in man["tasks"]}
    promps = {
        t: ProMP.load(root / "promp" / f"{t}.npz")
        for t in man["tasks"]
        if (root / "promp" / f"{t}.npz").is_file()
    }
    thr = min(man["detection_threshold"], man["success_threshold"], 0.05)
    from taskverify.models.detector import class_roles

    roles = class_roles(names, specs.values())
    if backend == "onnx":
        from taskverify.models.deploy import load_onnx, onnx_frames

        onnx_det, onnx_reg = load_onnx(root, meta=export)
        if onnx_det.class_names != list(names):
            raise InputError(
                root / "onnx", f"exported for classes {onnx_det.class_names}, not {names}"
            )

        def detector(frames):
            return onnx_det.detect_frames(frames, roles, score_threshold=thr)

        regressor, prepare = onnx_reg.poses, onnx_frames
    else:
        from taskverify.models import load_detector, load_regressor
        from taskverify.models.detector import detect_frames, frame_tensors
        from taskverify.models.regressor import regress_frames

        det = load_detector(root / "detector", names, device=device)
        reg = load_regressor(root / "regressor", names, device=device)

        def prepare(images):
            return frame_tensors(images, device)

        def detector(frames):
            return detect_frames(det, frames, roles, score_threshold=thr)

        def regressor(frames, index, boxes, labels):
            return regress_frames(reg, frames, index, boxes, labels)

    verifier = None
    source = success_source or man.get("success_source", "detector")
    if source not in SUCCESS_SOURCES:
        raise InputError(
            None, f"unknown success source {source!r}; known: {SUCCESS_SOURCES}", "success"
        )
    if source == "verifier":
        from taskverify.models.verifier import VerifierModel

        verifier = VerifierModel.load(root / "verifier", device=device)
        missing = [t for t in man["tasks"] if t not in verifier.tasks]
        if missing:
            raise InputError(root / "verifier", f"has no output for tasks {missing}")
    parts = {
        "detector": detector,
        "regressor": regressor,
        "specs": specs,
        "cameras": cams,
        "promps": promps,
        "class_names": names,
        "prepare": prepare,
        "verifier": verifier,
        "success_threshold": man["success_threshold"],
        "detection_threshold": man["detection_threshold"],
        "hides_object": man["success_hides_object"],
    }
    return parts, backend
