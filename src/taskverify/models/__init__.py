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

from taskverify.models.checkpoint import load_detector, load_regressor
from taskverify.models.data import CocoSamples, GeneratedSamples, Sample, SampleSource
from taskverify.models.detector import build_detector, detect, detector_class_names
from taskverify.models.regressor import (
    PoseRegressor,
    add_poses,
    build_regressor,
    class_symmetry_orders,
    predict_poses,
)
from taskverify.models.train import TrainResult, train_detector, train_regressor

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
