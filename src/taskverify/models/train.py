"""The training loop of the detector and the pose regressor (paper II-A), resumable and
seeded; each network's batches, validation and entry point are in
:mod:`taskverify.models.detector_training` and :mod:`taskverify.models.regressor_training`.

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
from taskverify.models import checkpoint as ckpt
from taskverify.models.data import SampleSource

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
def torch_settings(threads: int, deterministic: bool) -> Iterator[None]:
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


class StepBatches:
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
def frozen_batchnorm(model: nn.Module) -> Iterator[None]:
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
class TrainJob:
    """What differs between the detector and the regressor training."""

    kind: str
    model: nn.Module
    batches: StepBatches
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


def run_training(
    job: TrainJob,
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


def training_hash(kind: str, cfg: TrainConfig, *extra: Any) -> str:
    d = {
        k: v
        for k, v in dataclasses.asdict(cfg).items()
        if k not in _NOT_HASHED and not k.startswith(_OTHER_NETWORK[kind])
    }
    return config_hash(d, kind, *extra)


def cache_validation(source: SampleSource | None, n: int) -> list:
    if source is None:
        return []
    return [source[i] for i in range(min(n, len(source)))]
