"""Detector, pose regressor, losses, training and checkpoints (paper II-A).

One Faster R-CNN detects every task's object, target and success classes; a pose regressor
takes a crop of each detected box with its class and gives the object's image-plane pose
``(x, y, theta)``. Both train from scratch on the synthetic images, are saved as
safetensors with a JSON config, and resume after an interruption.

Typical use::

    names = detector_class_names(specs)
    det = train_detector("synth/coco.json", "models/detector", cfg.train)
    reg = train_regressor("synth/coco.json", "models/regressor",
                          class_symmetry_orders(specs), cfg.train)
    detector = load_detector("models/detector", names)
    detections = detect(detector, [image])
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# name -> module: loaded on first use, so that importing a light part of the package (the
# model folder's manifest, models.bundle) does not import torch
_EXPORTS = {
    "load_detector": "checkpoint",
    "load_regressor": "checkpoint",
    "CocoSamples": "data",
    "GeneratedSamples": "data",
    "Sample": "data",
    "SampleSource": "data",
    "build_detector": "detector",
    "detect": "detector",
    "detector_class_names": "detector",
    "PoseRegressor": "regressor",
    "add_poses": "regressor",
    "build_regressor": "regressor",
    "class_symmetry_orders": "regressor",
    "predict_poses": "regressor",
    "TrainResult": "train",
    "train_detector": "detector_training",
    "train_regressor": "regressor_training",
}
__all__ = [
    "CocoSamples",
    "GeneratedSamples",
    "PoseRegressor",
    "Sample",
    "SampleSource",
    "TrainResult",
    "add_poses",
    "build_detector",
    "build_regressor",
    "class_symmetry_orders",
    "detect",
    "detector_class_names",
    "load_detector",
    "load_regressor",
    "predict_poses",
    "train_detector",
    "train_regressor",
]

if TYPE_CHECKING:
    from taskverify.models.checkpoint import load_detector, load_regressor
    from taskverify.models.data import CocoSamples, GeneratedSamples, Sample, SampleSource
    from taskverify.models.detector import build_detector, detect, detector_class_names
    from taskverify.models.detector_training import train_detector
    from taskverify.models.regressor import (
        PoseRegressor,
        add_poses,
        build_regressor,
        class_symmetry_orders,
        predict_poses,
    )
    from taskverify.models.regressor_training import train_regressor
    from taskverify.models.train import TrainResult


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'taskverify.models' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"taskverify.models.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return list(__all__)
