"""Training of the detector and the pose regressor (paper II-A), resumable and seeded.

Both trainings read a sample source (:mod:`taskverify.models.data`; a COCO file path
works too) and run SGD with momentum and weight decay, a linear warm-up and tenfold
learning-rate drops, validate on a held-out split as they go, and keep a checkpoint
(:mod:`taskverify.models.checkpoint`) in ``out_dir``.

Reproducibility: everything random in step ``s`` is drawn from ``(seed, s)``: which samples
form the batch (a seeded permutation per epoch), their augmentation (a NumPy generator per
sample) and the network's own randomness (``torch.manual_seed`` at the start of the step:
RPN/RoI sampling, dropout). Together with the saved weights and momentum buffers this makes
a run resumed from a checkpoint end with the same weights as an uninterrupted one (bit for
bit on a CPU; on CUDA, deterministic kernels are not forced since torchvision's
deterministic RoI-align is a slow fallback), and it does not matter how many data-loader
workers there are.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from taskverify.config import TrainConfig, config_hash
from taskverify.errors import InputError
from taskverify.geometry.angles import wrap_to_symmetry
from taskverify.models import checkpoint as ckpt
from taskverify.models.data import SampleSource, fingerprint, open_samples, split_train_val
from taskverify.models.detector import build_detector
from taskverify.models.losses import pose_loss
from taskverify.models.metrics import detection_metrics, pose_errors
from taskverify.models.regressor import (
    build_regressor,
    crop_boxes,
    decode_pose,
    encode_pose,
    jitter_boxes,
)

log = logging.getLogger(__name__)

# TrainConfig fields that change neither the weights nor the data order.
_NOT_HASHED = ("device", "workers", "threads", "checkpoint_every", "val_every", "val_images")


@dataclass
class TrainResult:
    """What a training run returns.

    Attributes
    ----------
    model : nn.Module
        The trained network, in eval mode.
    directory : Path
        Its checkpoint folder.
    step : int
        Steps done (the configured iterations unless interrupted).
    history : list of dict
        One entry per validation: ``step``, ``train_loss`` (mean since the last entry),
        ``lr``, ``val_loss`` and the kind's measures (see ``taskverify.models.metrics``).
    seconds : float
        Wall time of this call (0 when the checkpoint was complete).
    samples_per_second : float
        Training images (detector) or crops (regressor) per second of training steps
        (validation and checkpoint writing excluded).
    """

    model: nn.Module
    directory: Path
    step: int
    history: list[dict[str, Any]] = field(default_factory=list)
    seconds: float = 0.0
    samples_per_second: float = float("nan")


# ----------------------------------------------------------------------------- schedule
def learning_rate(
    step: int, base: float, iterations: int, warmup: int, drops: Sequence[float]
) -> float:
    """Learning rate at ``step``: linear warm-up from base / 1000, then tenfold drops.

    Parameters
    ----------
    step : int
        0-based step.
    base : float
    iterations : int
        Total steps.
    warmup : int
        Warm-up steps.
    drops : sequence of float
        Fractions of ``iterations`` at which the rate is divided by 10.
    """
    factor = 1.0
    if step < warmup:
        alpha = step / warmup
        factor = 1e-3 * (1 - alpha) + alpha
    n_drops = sum(step >= round(f * iterations) for f in drops)
    return base * factor * 0.1**n_drops


def resolve_device(name: str) -> torch.device:
    """``"auto"`` -> CUDA when available, else CPU; ``"cpu"`` / ``"cuda"`` as given."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in ("cpu", "cuda") and not name.startswith("cuda:"):
        raise InputError(None, f"expected auto, cpu or cuda, got {name!r}", "train.device")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(None, "CUDA was asked for but is not available", "train.device")
    return torch.device(name)


@contextlib.contextmanager
def _torch_settings(threads: int, deterministic: bool) -> Iterator[None]:
    """Set the CPU thread count and deterministic algorithms; restore them afterwards."""
    old_threads = torch.get_num_threads()
    old_det = torch.are_deterministic_algorithms_enabled()
    old_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    n = threads if threads > 0 else len(os.sched_getaffinity(0))
    torch.set_num_threads(max(1, n))
    if deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        yield
    finally:
        torch.set_num_threads(old_threads)
        torch.use_deterministic_algorithms(old_det, warn_only=old_warn)


def _step_seed(seed: int, step: int) -> int:
    return int(np.random.SeedSequence([seed, step]).generate_state(1)[0])


class _StepBatches:
    """Map-style: item ``s`` is the whole batch of step ``s`` (so workers stay seeded).

    Sample positions ``s * batch + j`` run through epochs of ``n`` items, each epoch in the
    order of a permutation seeded by ``(seed, epoch)``.
    """

    def __init__(self, n: int, batch: int, seed: int, make: Callable[[list, list], Any]):
        self.n, self.batch, self.seed, self.make = n, batch, seed, make
        self._perm: tuple[int, np.ndarray] | None = None

    def indices(self, step: int) -> list[int]:
        out = []
        for pos in range(step * self.batch, (step + 1) * self.batch):
            epoch = pos // self.n
            if self._perm is None or self._perm[0] != epoch:
                perm = np.random.default_rng([self.seed, 11, epoch]).permutation(self.n)
                self._perm = (epoch, perm)
            out.append(int(self._perm[1][pos % self.n]))
        return out

    def __getitem__(self, step: int):
        idx = self.indices(step)
        rngs = [np.random.default_rng([self.seed, 13, step, j]) for j in range(len(idx))]
        return self.make(idx, rngs)


@contextlib.contextmanager
def _frozen_batchnorm(model: nn.Module) -> Iterator[None]:
    """Keep BatchNorm statistics fixed while computing a validation loss in train mode."""
    bns = [m for m in model.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    modes = [m.training for m in bns]
    for m in bns:
        m.eval()
    try:
        yield
    finally:
        for m, mode in zip(bns, modes, strict=True):
            m.train(mode)


# ----------------------------------------------------------------------------- the loop
@dataclass
class _Job:
    """What differs between the detector and the regressor training."""

    kind: str
    model: nn.Module
    batches: _StepBatches
    loss: Callable[[Any], tuple[torch.Tensor, int]]  # batch -> (loss, samples in batch)
    validate: Callable[[], dict[str, float]]
    iterations: int
    lr: float
    warmup: int
    drops: Sequence[float]
    meta: dict[str, Any]  # config.json content besides step/history/complete


OPTIMIZERS = ("sgd", "adamw")


def make_optimizer(cfg: TrainConfig, decay: list, no_decay: list, lr: float):
    """The optimiser of ``cfg.optimizer``; weight decay only on weights (not biases, norms).

    ``"sgd"``: momentum ``cfg.momentum`` and L2 weight decay ``cfg.weight_decay``, as in the
    paper. ``"adamw"``: Adam with decoupled weight decay ``cfg.weight_decay`` (betas 0.9,
    0.999); neither profile uses it (docs/experiments/quick-training-variants.md).
    """
    groups = [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay}]
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(groups, lr=lr, momentum=cfg.momentum, weight_decay=0.0)
    if cfg.optimizer == "adamw":
        groups[1]["weight_decay"] = 0.0
        return torch.optim.AdamW(groups, lr=lr)
    raise InputError(None, f"unknown optimizer {cfg.optimizer!r}; known: {OPTIMIZERS}", "train")


def _run(
    job: _Job,
    cfg: TrainConfig,
    out_dir: Path,
    seed: int,
    device: torch.device,
    resume: bool,
    progress: bool | None,
    on_step: Callable[[int, dict[str, float]], None] | None,
) -> TrainResult:
    model = job.model.to(device)
    decay, no_decay = [], []
    for p in model.parameters():
        if p.requires_grad:
            (no_decay if p.ndim <= 1 else decay).append(p)
    opt = make_optimizer(cfg, decay, no_decay, job.lr)
    start, history = 0, []
    running = [0.0, 0]  # sum and count of the training losses since the last validation
    if resume and (out_dir / ckpt.CONFIG_FILE).is_file():
        saved = ckpt.read_config(out_dir, job.kind)
        if saved.get("config_hash") == job.meta["config_hash"]:
            start, history = saved["step"], list(saved.get("history", []))
            running = list(saved.get("running_loss", running))
            ckpt.load_weights(model, out_dir / ckpt.MODEL_FILE, start)
            if start < job.iterations:
                ckpt.load_optimizer(out_dir, model, opt, start)
            log.info("%s: resuming from step %d in %s", job.kind, start, out_dir)
        else:
            log.warning("%s: %s was trained with other settings; starting over", job.kind, out_dir)

    def save(step: int) -> None:
        meta = job.meta | {
            "step": step,
            "complete": step >= job.iterations,
            "history": history,
            "running_loss": running,
        }
        ckpt.save_checkpoint(out_dir, job.kind, model, meta, opt)

    if start >= job.iterations:
        model.eval()
        return TrainResult(model, out_dir, start, history)

    show = progress if progress is not None else sys.stderr.isatty()
    loader = torch.utils.data.DataLoader(
        job.batches,
        batch_size=None,
        sampler=range(start, job.iterations),
        num_workers=cfg.workers,
        collate_fn=_identity,
        pin_memory=device.type == "cuda",
    )
    from tqdm.auto import tqdm

    bar = tqdm(total=job.iterations, initial=start, desc=f"train {job.kind}", disable=not show)
    step, consistent, seen, t0, t_aside = start, True, 0, time.perf_counter(), 0.0
    try:
        for batch in loader:
            lr = learning_rate(step, job.lr, job.iterations, job.warmup, job.drops)
            for g in opt.param_groups:
                g["lr"] = lr
            torch.manual_seed(_step_seed(seed, step))
            model.train()
            consistent = False
            loss, count = job.loss(batch)
            if not torch.isfinite(loss):
                raise RuntimeError(
                    f"{job.kind} training diverged at step {step} (loss {loss.item()}); "
                    "lower the learning rate"
                )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            step += 1
            consistent = True
            seen += count
            running[0] += float(loss.detach())
            running[1] += 1
            bar.update(1)
            bar.set_postfix(loss=f"{running[0] / running[1]:.4f}", refresh=False)
            done = step >= job.iterations
            t_pause = time.perf_counter()
            if done or step % cfg.val_every == 0:
                entry = {"step": step, "train_loss": running[0] / running[1], "lr": lr}
                entry |= job.validate()
                # JSON has no NaN: a measure that is undefined (e.g. nothing found) is null.
                entry = {k: None if v != v else v for k, v in entry.items()}
                history.append(entry)
                running[:] = [0.0, 0]
                log.info("%s step %d: %s", job.kind, step, _fmt(entry))
            if done or step % cfg.checkpoint_every == 0:
                save(step)
            t_aside += time.perf_counter() - t_pause
            if on_step is not None:
                on_step(step, {"loss": float(loss.detach()), "lr": lr})
    except BaseException:
        # Interrupted between steps (e.g. by on_step or Ctrl-C while waiting for data):
        # the state is that of a finished step, so keep it for resuming.
        if consistent and step > start:
            save(step)
        raise
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    model.eval()
    rate = seen / max(seconds - t_aside, 1e-9)
    return TrainResult(model, out_dir, step, history, seconds, rate)


def _identity(batch):
    return batch


def _fmt(entry: dict[str, Any]) -> str:
    return ", ".join(
        f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in entry.items()
    )


# Settings of the other network: a detector checkpoint stays valid when only the
# regressor's settings change, and the other way round.
_OTHER_NETWORK = {
    "detector": ("regressor_", "angle_weight"),
    "regressor": ("detector_",),
}


def _hash(kind: str, cfg: TrainConfig, *extra: Any) -> str:
    d = {
        k: v
        for k, v in dataclasses.asdict(cfg).items()
        if k not in _NOT_HASHED and not k.startswith(_OTHER_NETWORK[kind])
    }
    return config_hash(d, kind, *extra)


# ----------------------------------------------------------------------------- detector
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
    with _torch_settings(cfg.threads, deterministic=device.type == "cpu"):
        torch.manual_seed(seed)
        net = model if model is not None else build_detector(names, cfg)
        # NHWC: the CPU convolution kernels' layout (a training step ~1.3x faster).
        net = net.to(memory_format=torch.channels_last)
        if list(getattr(net, "class_names", names)) != names:
            raise InputError(None, "the model's classes differ from the data's", "model")
        val_items = _cache_validation(val_src, cfg.val_images)
        batches = _StepBatches(
            len(train_src), cfg.detector_batch, seed, _DetectorBatch(train_src, cfg.detector_hflip)
        )

        def loss_fn(batch):
            images = [im.to(device, non_blocking=True).float() / 255.0 for im, _ in batch]
            targets = [{k: v.to(device) for k, v in t.items()} for _, t in batch]
            losses = net(images, targets)
            return sum(losses.values()), len(batch)

        def validate() -> dict[str, float]:
            return _validate_detector(net, val_items, device, cfg.detector_batch)

        job = _Job(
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
                "config_hash": _hash("detector", cfg, names, seed, fingerprint(train_src)),
            },
        )
        return _run(job, cfg, Path(out_dir), seed, device, resume, progress, on_step)


def _cache_validation(source: SampleSource | None, n: int) -> list:
    if source is None:
        return []
    return [source[i] for i in range(min(n, len(source)))]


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
        with _frozen_batchnorm(model):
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


# ----------------------------------------------------------------------------- regressor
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
    with _torch_settings(cfg.threads, deterministic=device.type == "cpu"):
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
        batches = _StepBatches(len(train_src), cfg.regressor_batch, seed, maker)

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

        job = _Job(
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
                "config_hash": _hash(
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
        return _run(job, cfg, Path(out_dir), seed, device, resume, progress, on_step)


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
