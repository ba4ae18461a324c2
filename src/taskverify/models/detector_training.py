"""Training of the detector (paper II-A): its batches of augmented images, its
validation, and :func:`train_detector`, run by the loop of :mod:`taskverify.models.train`."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from taskverify.config import TrainConfig
from taskverify.errors import InputError
from taskverify.models import checkpoint as ckpt
from taskverify.models.data import SampleSource, fingerprint, open_samples, split_train_val
from taskverify.models.detector import build_detector
from taskverify.models.metrics import detection_metrics
from taskverify.models.train import (
    StepBatches,
    TrainJob,
    TrainResult,
    cache_validation,
    frozen_batchnorm,
    resolve_device,
    run_training,
    torch_settings,
    training_hash,
)


def _detector_item(sample, rng: np.random.Generator, hflip: bool):
    """One training image: uint8 (3, H, W) tensor and its target (flipped at random)."""
    img = np.ascontiguousarray(sample.image)
    boxes = np.asarray(sample.boxes, np.float32).reshape(-1, 4)
    keep = (boxes[:, 2] - boxes[:, 0] >= 1) & (boxes[:, 3] - boxes[:, 1] >= 1)
    boxes, labels = boxes[keep], np.asarray(sample.labels, np.int64)[keep]
    if hflip and rng.random() < 0.5:
        w = img.shape[1]
        img = np.ascontiguousarray(img[:, ::-1])
        boxes = np.stack([w - 1 - boxes[:, 2], boxes[:, 1], w - 1 - boxes[:, 0], boxes[:, 3]], 1)
    target = {"boxes": torch.from_numpy(boxes), "labels": torch.from_numpy(labels)}
    return torch.from_numpy(img).permute(2, 0, 1), target


class _DetectorBatch:
    def __init__(self, source: SampleSource, hflip: bool):
        self.source, self.hflip = source, hflip

    def __call__(self, indices, rngs):
        return [
            _detector_item(self.source[i], r, self.hflip)
            for i, r in zip(indices, rngs, strict=True)
        ]


def train_detector(
    data: SampleSource | str | os.PathLike,
    out_dir: str | os.PathLike,
    cfg: TrainConfig | None = None,
    *,
    class_names: Sequence[str] | None = None,
    val_data: SampleSource | str | os.PathLike | None = None,
    image_dir: str | os.PathLike | None = None,
    seed: int = 0,
    resume: bool = True,
    progress: bool | None = None,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    model: nn.Module | None = None,
) -> TrainResult:
    """Train the Faster R-CNN detector on annotated images.

    Parameters
    ----------
    data : sample source or path
        Training samples, or a COCO file (images relative to ``image_dir``, default the
        file's folder).
    out_dir : path
        Checkpoint folder (see :mod:`taskverify.models.checkpoint`).
    cfg : TrainConfig, optional
        ``detector_*`` fields, optimiser and validation settings.
    class_names : sequence of str, optional
        Detector classes ``"task/class"``; default the data's.
    val_data : sample source or path, optional
        Validation samples; default a held-out ``cfg.val_fraction`` of ``data``.
    seed : int
    resume : bool
        Continue from the checkpoint in ``out_dir`` when it has the same settings (a
        complete one is returned as is); else start over.
    progress : bool, optional
        Progress bar; default only when stderr is a terminal.
    on_step : callable, optional
        ``on_step(step, {"loss", "lr"})`` after every step; if it raises, a checkpoint of
        that step is saved first (the run can be resumed).
    model : nn.Module, optional
        A detector from :func:`build_detector` with injected parts (default: built from
        ``cfg``). Resuming and :func:`load_detector` then need the same parts.

    Returns
    -------
    TrainResult
        ``history`` entries carry ``val_loss`` and its parts (``val_loss_classifier``,
        ``val_loss_box_reg``, ``val_loss_objectness``, ``val_loss_rpn_box_reg``),
        ``recall``, ``mean_iou``, ``precision``, ``center_error_px`` (detections scoring
        >= 0.5, IoU >= 0.5).
    """
    cfg = cfg or TrainConfig()
    source = open_samples(data, class_names, image_dir)
    names = list(source.class_names)
    if val_data is not None:
        train_src, val_src = source, open_samples(val_data, names, image_dir)
    else:
        train_src, val_src = split_train_val(source, cfg.val_fraction, seed)
    if len(train_src) == 0:
        where = data if isinstance(data, str | os.PathLike) else None
        raise InputError(where, "no training images (every image went to validation, or none)")
    device = resolve_device(cfg.device)
    with torch_settings(cfg.threads, deterministic=device.type == "cpu"):
        torch.manual_seed(seed)
        net = model if model is not None else build_detector(names, cfg)
        # NHWC: the CPU convolution kernels' layout (a training step ~1.3x faster).
        net = net.to(memory_format=torch.channels_last)
        if list(getattr(net, "class_names", names)) != names:
            raise InputError(None, "the model's classes differ from the data's", "model")
        val_items = cache_validation(val_src, cfg.val_images)
        batches = StepBatches(
            len(train_src), cfg.detector_batch, seed, _DetectorBatch(train_src, cfg.detector_hflip)
        )

        def loss_fn(batch):
            images = [im.to(device, non_blocking=True).float() / 255.0 for im, _ in batch]
            targets = [{k: v.to(device) for k, v in t.items()} for _, t in batch]
            losses = net(images, targets)
            return sum(losses.values()), len(batch)

        def validate() -> dict[str, float]:
            return _validate_detector(net, val_items, device, cfg.detector_batch)

        job = TrainJob(
            kind="detector",
            model=net,
            batches=batches,
            loss=loss_fn,
            validate=validate,
            iterations=cfg.detector_iterations,
            lr=cfg.detector_lr,
            warmup=cfg.detector_warmup,
            drops=cfg.detector_lr_steps,
            meta={
                "class_names": names,
                "architecture": ckpt.architecture("detector", cfg),
                "train": dataclasses.asdict(cfg),
                "seed": seed,
                "iterations": cfg.detector_iterations,
                "train_images": len(train_src),
                "val_images": 0 if val_src is None else len(val_src),
                "config_hash": training_hash("detector", cfg, names, seed, fingerprint(train_src)),
            },
        )
        return run_training(job, cfg, Path(out_dir), seed, device, resume, progress, on_step)


@torch.no_grad()
def _validate_detector(model, samples, device, batch: int) -> dict[str, float]:
    if not samples:
        return {}
    parts: dict[str, float] = {}
    n = 0
    results = []
    for start in range(0, len(samples), batch):
        chunk = samples[start : start + batch]
        items = [_detector_item(s, None, hflip=False) for s in chunk]
        images = [im.to(device).float() / 255.0 for im, _ in items]
        targets = [{k: v.to(device) for k, v in t.items()} for _, t in items]
        model.train()
        with frozen_batchnorm(model):
            for k, v in model(images, targets).items():
                parts[k] = parts.get(k, 0.0) + float(v) * len(chunk)
        n += len(chunk)
        model.eval()
        for s, out in zip(chunk, model(images), strict=True):
            results.append(
                {
                    "gt_boxes": s.boxes,
                    "gt_labels": s.labels,
                    "gt_centers": s.centers,
                    "boxes": out["boxes"].cpu().numpy(),
                    "labels": out["labels"].cpu().numpy(),
                    "scores": out["scores"].cpu().numpy(),
                }
            )
    metrics = detection_metrics(results, score_threshold=0.5, iou_threshold=0.5)
    keys = ("recall", "mean_iou", "precision", "center_error_px")
    losses = {f"val_{k}": v / n for k, v in parts.items()}  # val_loss_classifier, ...
    return {"val_loss": sum(parts.values()) / n} | losses | {k: metrics[k] for k in keys}
