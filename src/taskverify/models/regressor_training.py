"""Training of the pose regressor (paper II-A): crops of posed objects with jittered
boxes, its validation, and :func:`train_regressor`, run by the loop of
:mod:`taskverify.models.train`."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from taskverify.config import TrainConfig
from taskverify.errors import InputError
from taskverify.geometry.angles import wrap_to_symmetry
from taskverify.models import checkpoint as ckpt
from taskverify.models.data import SampleSource, fingerprint, open_samples, split_train_val
from taskverify.models.losses import pose_loss
from taskverify.models.metrics import pose_errors
from taskverify.models.regressor import (
    build_regressor,
    crop_boxes,
    decode_pose,
    encode_pose,
    jitter_boxes,
)
from taskverify.models.train import (
    StepBatches,
    TrainJob,
    TrainResult,
    resolve_device,
    run_training,
    torch_settings,
    training_hash,
)


def _pose_objects(sample, classes: set[int] | None) -> np.ndarray:
    """Indices of a sample's objects with a known centre and angle (and wanted class)."""
    ok = np.isfinite(sample.thetas) & np.isfinite(sample.centers).all(axis=1)
    if classes is not None:
        ok &= np.isin(sample.labels, list(classes))
    return np.flatnonzero(ok)


class _RegressorBatch:
    """Crops of one random posed object per drawn image, with jittered boxes.

    Items are ``(crop, label, window, centre, theta)``: the pose is coded relative to the
    crop's window (:meth:`PoseRegressor.windows` of the jittered box), which is what the
    network sees."""

    def __init__(
        self, source, crop: int, shift: float, scale: float, classes, windows, hflip=False
    ):
        self.hflip = bool(hflip)
        self.source, self.crop, self.shift, self.scale, self.classes = (
            source,
            crop,
            shift,
            scale,
            classes,
        )
        self.windows = windows  # boxes -> the windows cropped (PoseRegressor.windows)

    def item(self, sample, k: int, rng: np.random.Generator | None):
        h, w = sample.image.shape[:2]
        box = sample.boxes[k : k + 1]
        if rng is not None:
            box = jitter_boxes(box, rng, self.shift, self.scale, (w, h))
        box_t = torch.as_tensor(box, dtype=torch.float32)
        win = self.windows(box_t)
        # Only the crop window (plus the bilinear taps' margin) becomes float: converting the
        # whole image for one crop would cost most of a step. Windows are cut at the image's
        # edges, and RoI-align reads zeros beyond them either way, so the crop is the same
        # as from the whole image.
        wx0, wy0, wx1, wy1 = (float(v) for v in win[0])
        x0, y0 = max(0, int(np.floor(wx0)) - 2), max(0, int(np.floor(wy0)) - 2)
        x1, y1 = min(w, int(np.ceil(wx1)) + 3), min(h, int(np.ceil(wy1)) + 3)
        x0, y0 = min(x0, max(0, x1 - 1)), min(y0, max(0, y1 - 1))
        window = np.ascontiguousarray(sample.image[y0:y1, x0:x1])
        img = torch.from_numpy(window).permute(2, 0, 1).float() / 255
        shifted = win - torch.tensor([x0, y0, x0, y0], dtype=torch.float32)
        crop = crop_boxes(img, shifted, self.crop)[0]
        center = torch.as_tensor(sample.centers[k], dtype=torch.float32)
        theta = float(sample.thetas[k])
        if self.hflip and rng is not None and rng.random() < 0.5:
            # the crop mirrored left-right about its window's centre, and the pose with it
            crop = crop.flip(-1)
            center = torch.stack([win[0, 0] + win[0, 2] - center[0], center[1]])
            theta = math.pi - theta
        return (crop, int(sample.labels[k]), win[0], center, theta)  # pose coded on the window

    def __call__(self, indices, rngs):
        items = []
        for i, rng in zip(indices, rngs, strict=True):
            sample = self.source[i]
            objs = _pose_objects(sample, self.classes)
            if len(objs):
                items.append(self.item(sample, int(objs[rng.integers(len(objs))]), rng))
        return _stack(items)


def _stack(items):
    if not items:
        return None
    crops, labels, boxes, centers, thetas = zip(*items, strict=True)
    return (
        torch.stack(crops),
        torch.tensor(labels, dtype=torch.int64),
        torch.stack(boxes),
        torch.stack(centers),
        torch.tensor(thetas, dtype=torch.float32),
    )


def train_regressor(
    data: SampleSource | str | os.PathLike,
    out_dir: str | os.PathLike,
    symmetry_orders: dict[str, int],
    cfg: TrainConfig | None = None,
    *,
    class_names: Sequence[str] | None = None,
    classes: Sequence[str] | None = None,
    val_data: SampleSource | str | os.PathLike | None = None,
    image_dir: str | os.PathLike | None = None,
    seed: int = 0,
    resume: bool = True,
    progress: bool | None = None,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    model: nn.Module | None = None,
) -> TrainResult:
    """Train the pose regressor on crops of jittered true boxes, with the loss of eq. (1).

    Each step draws ``cfg.regressor_batch`` images; from each, one object with a known
    ``center`` and ``theta`` (of ``classes``, default all) is cropped from its true box
    shifted and rescaled at random (``cfg.regressor_jitter_*``), so that the network sees
    boxes as imprecise as a detector's and the object not always centred.

    Parameters
    ----------
    data, out_dir, cfg, class_names, val_data, image_dir, seed, resume, progress, on_step
        As :func:`train_detector` (``regressor_*`` fields).
    symmetry_orders : dict str -> int
        Symmetry order of each class's angle (see :func:`class_symmetry_orders`).
    classes : sequence of str, optional
        Train on these classes only (the one-hot still spans all ``class_names``).
    model : PoseRegressor, optional
        Default built from ``cfg``.

    Returns
    -------
    TrainResult
        ``history`` entries carry ``val_loss`` (and its unweighted terms ``val_position``,
        ``val_angle``), ``center_error_px``,
        ``box_center_error_px`` (of the same jittered boxes, for comparison) and
        ``theta_error_rad``, on the validation objects with fixed jittered boxes.
    """
    cfg = cfg or TrainConfig()
    source = open_samples(data, class_names, image_dir)
    names = list(source.class_names)
    if val_data is not None:
        train_src, val_src = source, open_samples(val_data, names, image_dir)
    else:
        train_src, val_src = split_train_val(source, cfg.val_fraction, seed)
    wanted = None
    if classes is not None:
        unknown = [c for c in classes if c not in names]
        if unknown:
            raise InputError(None, f"unknown classes {unknown}; have {names}", "classes")
        wanted = {names.index(c) + 1 for c in classes}
    device = resolve_device(cfg.device)
    with torch_settings(cfg.threads, deterministic=device.type == "cpu"):
        torch.manual_seed(seed)
        net = model if model is not None else build_regressor(names, symmetry_orders, cfg)
        if net.class_names != names:
            raise InputError(None, "the model's classes differ from the data's", "model")
        maker = _RegressorBatch(
            train_src,
            net.crop,
            cfg.regressor_jitter_shift,
            cfg.regressor_jitter_scale,
            wanted,
            net.windows,
            cfg.regressor_hflip,
        )
        val_batch = _regressor_validation_set(maker, val_src, cfg.val_images, seed)
        batches = StepBatches(len(train_src), cfg.regressor_batch, seed, maker)

        def loss_fn(batch):
            if batch is None:  # no posed object in any drawn image
                return torch.zeros((), device=device, requires_grad=True), 0
            crops, labels, boxes, centers, thetas = (t.to(device) for t in batch)
            orders = net.label_orders(labels)
            raw = net(crops, labels)
            offset, _ = encode_pose(boxes, centers, thetas, orders)
            loss, _ = pose_loss(raw[:, :2], offset, raw[:, 2:], thetas, orders, cfg.angle_weight)
            return loss, len(labels)

        def validate() -> dict[str, float]:
            return _validate_regressor(net, val_batch, device, cfg.angle_weight)

        job = TrainJob(
            kind="regressor",
            model=net,
            batches=batches,
            loss=loss_fn,
            validate=validate,
            iterations=cfg.regressor_iterations,
            lr=cfg.regressor_lr,
            warmup=cfg.regressor_warmup,
            drops=cfg.regressor_lr_steps,
            meta={
                "class_names": names,
                "symmetry_orders": net.symmetry_orders,
                "architecture": ckpt.architecture("regressor", cfg),
                "train": dataclasses.asdict(cfg),
                "seed": seed,
                "iterations": cfg.regressor_iterations,
                "classes": None if classes is None else list(classes),
                "train_images": len(train_src),
                "config_hash": training_hash(
                    "regressor",
                    cfg,
                    names,
                    net.symmetry_orders,
                    seed,
                    fingerprint(train_src),
                    classes,
                ),
            },
        )
        return run_training(job, cfg, Path(out_dir), seed, device, resume, progress, on_step)


def _regressor_validation_set(maker: _RegressorBatch, source, n_images: int, seed: int):
    """All posed objects of the first validation images, boxes jittered once (seeded)."""
    if source is None:
        return None
    items = []
    for i in range(min(n_images, len(source))):
        sample = source[i]
        for k in _pose_objects(sample, maker.classes):
            items.append(maker.item(sample, int(k), np.random.default_rng([seed, 17, i, int(k)])))
    return _stack(items)


@torch.no_grad()
def _validate_regressor(model, batch, device, angle_weight: float) -> dict[str, float]:
    if batch is None:
        return {}
    model.eval()
    crops, labels, boxes, centers, thetas = (t.to(device) for t in batch)
    orders = model.label_orders(labels)
    raw = torch.cat(
        [model(c, lab) for c, lab in zip(crops.split(64), labels.split(64), strict=True)]
    )
    offset, _ = encode_pose(boxes, centers, thetas, orders)
    loss, parts = pose_loss(raw[:, :2], offset, raw[:, 2:], thetas, orders, angle_weight)
    xy, theta = decode_pose(boxes, raw, orders)
    orders_np = orders.cpu().numpy()
    theta_np = np.array(
        [wrap_to_symmetry(t, int(n)) for t, n in zip(theta.cpu().numpy(), orders_np, strict=True)]
    )
    errors = pose_errors(
        xy.cpu().numpy(),
        theta_np,
        centers.cpu().numpy(),
        thetas.cpu().numpy(),
        orders_np,
        boxes.cpu().numpy(),
    )
    return {
        "val_loss": float(loss),
        "val_position": float(parts["position"]),
        "val_angle": float(parts["angle"]),
    } | errors
