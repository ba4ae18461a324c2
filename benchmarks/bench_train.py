"""Training throughput of the detector and the pose regressor on the toy set, vs torchvision.

Baselines, measured in the same process on the same batches:

* detector: torchvision's ``fasterrcnn_mobilenet_v3_large_320_fpn(weights=None,
  weights_backbone=None)``, its smallest Faster R-CNN (internal resolution 320, its
  default), with the same number of classes;
* regressor: torchvision's ``alexnet(weights=None, num_classes=4)`` trained as a plain
  4-output regressor on the paper's 227 x 227 crops (what the paper profile's network is,
  minus the class one-hot).

The quick detector is timed twice: as built (RoI-align by ``FastTrainRoIAlign``'s matrix
products in training) and with torchvision's own RoI-align kernel, the ratio of the two
being that module's gain.

Each model trains ``--steps`` SGD steps after ``--warmup`` untimed ones, data loading from
the JPEG files included (the same loader for all). Prints images (or crops) per second and
the ratio to the baseline.

Run: ``python benchmarks/bench_train.py [--steps N] [--threads T] [--paper]``; ``--paper``
also times the paper-profile networks (ZF detector at full resolution, AlexNet-like
regressor), which are slow on a CPU.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from functools import partial
from pathlib import Path

import torch
from torchvision.ops import MultiScaleRoIAlign

from taskverify.config import Config, TrainConfig
from taskverify.models.data import CocoSamples
from taskverify.models.detector import build_detector
from taskverify.models.detector_training import _DetectorBatch
from taskverify.models.losses import pose_loss
from taskverify.models.regressor import build_regressor, crop_windows, encode_pose
from taskverify.models.regressor_training import _RegressorBatch
from taskverify.models.toy import TOY_SYMMETRY_ORDERS, write_toy_coco
from taskverify.models.train import StepBatches


def time_steps(step_fn, batches, warmup: int, steps: int) -> float:
    """Seconds per step of ``step_fn(batch)`` over ``steps`` timed steps (loading included)."""
    for s in range(warmup):
        step_fn(batches[s])
    t0 = time.perf_counter()
    for s in range(warmup, warmup + steps):
        step_fn(batches[s])
    return (time.perf_counter() - t0) / steps


def detector_step(model, opt):
    def step(batch):
        images = [im.float() / 255 for im, _ in batch]
        targets = [t for _, t in batch]
        loss = sum(model(images, targets).values())
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def regressor_step(model, opt, angle_weight):
    def step(batch):
        crops, labels, boxes, centers, thetas = batch
        orders = model.label_orders(labels)
        raw = model(crops, labels)
        offset, _ = encode_pose(boxes, centers, thetas, orders)
        loss, _ = pose_loss(raw[:, :2], offset, raw[:, 2:], thetas, orders, angle_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def baseline_regressor_step(model, opt):
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)

    def step(batch):
        crops, _, boxes, centers, thetas = batch
        offset, vec = encode_pose(boxes, centers, thetas, torch.ones_like(thetas))
        loss = ((model((crops - mean) / std) - torch.cat([offset, vec], 1)) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def sgd(model, lr):
    return torch.optim.SGD(model.parameters(), lr=lr, momentum=0.9, weight_decay=5e-4)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--images", type=int, default=48, help="toy images to generate")
    ap.add_argument("--paper", action="store_true", help="also time the paper-profile nets")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    quick = Config.profile("quick").train
    paper = Config.profile("paper").train
    n = args.warmup + args.steps
    print(
        f"torch {torch.__version__}, {platform.processor() or platform.machine()}, "
        f"{args.threads} threads, {args.steps} timed steps after {args.warmup}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        coco = write_toy_coco(Path(tmp), args.images, seed=0)  # 400 x 320, as the paper
        src = CocoSamples(coco)
        names = src.class_names
        rows = []

        # ------------------------------------------------------------------ detector
        b = quick.detector_batch
        det_batches = StepBatches(len(src), b, 0, _DetectorBatch(src, hflip=True))
        det_batches = [det_batches[s] for s in range(n)]  # same batches for every model

        def run_detector(label, model, lr):
            torch.manual_seed(0)
            model.train()
            sec = time_steps(
                detector_step(model, sgd(model, lr)), det_batches, args.warmup, args.steps
            )
            rows.append(("detector", label, b / sec))

        from torchvision.models.detection import fasterrcnn_mobilenet_v3_large_320_fpn

        torch.manual_seed(0)
        run_detector(
            "baseline: torchvision fasterrcnn_mobilenet_v3_large_320_fpn (320 px)",
            fasterrcnn_mobilenet_v3_large_320_fpn(
                weights=None, weights_backbone=None, num_classes=len(names) + 1
            ),
            0.01,
        )
        torch.manual_seed(0)
        run_detector(
            f"taskverify small, quick profile ({quick.detector_min_size} px)",
            build_detector(names, quick),
            quick.detector_lr,
        )
        # The same network pooling with torchvision's RoI-align kernel in training too
        # (what FastTrainRoIAlign replaces there; both compute the same function).
        torch.manual_seed(0)
        tv_pool = build_detector(names, quick)
        tv_pool.roi_heads.box_roi_pool = MultiScaleRoIAlign(
            ["0"], output_size=quick.detector_roi_size, sampling_ratio=2
        )
        run_detector(
            "  the same, torchvision's RoI-align kernel in training",
            tv_pool,
            quick.detector_lr,
        )
        if args.paper:
            torch.manual_seed(0)
            run_detector(
                f"taskverify zf, paper profile ({paper.detector_min_size} px)",
                build_detector(names, paper),
                paper.detector_lr,
            )

        # ------------------------------------------------------------------ regressor
        def reg_batches(cfg: TrainConfig):
            maker = _RegressorBatch(
                src,
                cfg.regressor_crop,
                cfg.regressor_jitter_shift,
                cfg.regressor_jitter_scale,
                None,
                partial(
                    crop_windows,
                    square=cfg.regressor_square_crop,
                    context=cfg.regressor_crop_context,
                ),
            )
            sb = StepBatches(len(src), cfg.regressor_batch, 0, maker)
            return [sb[s] for s in range(n)]

        def run_regressor(label, step_fn, batches, crops_per_step):
            sec = time_steps(step_fn, batches, args.warmup, args.steps)
            rows.append(("regressor", label, crops_per_step / sec))

        paper_batches = reg_batches(paper)
        from torchvision.models import alexnet

        torch.manual_seed(0)
        base = alexnet(weights=None, num_classes=4).train()
        run_regressor(
            "baseline: torchvision alexnet(num_classes=4), 227 px crops",
            baseline_regressor_step(base, sgd(base, 1e-3)),
            paper_batches,
            paper.regressor_batch,
        )
        torch.manual_seed(0)
        model = build_regressor(names, TOY_SYMMETRY_ORDERS, quick).train()
        run_regressor(
            f"taskverify small, quick profile ({quick.regressor_crop} px crops)",
            regressor_step(model, sgd(model, quick.regressor_lr), quick.angle_weight),
            reg_batches(quick),
            quick.regressor_batch,
        )
        if args.paper:
            torch.manual_seed(0)
            model = build_regressor(names, TOY_SYMMETRY_ORDERS, paper).train()
            run_regressor(
                f"taskverify alexnet-like, paper profile ({paper.regressor_crop} px crops)",
                regressor_step(model, sgd(model, paper.regressor_lr), paper.angle_weight),
                paper_batches,
                paper.regressor_batch,
            )

    print(f"\n{'':10} {'model':70} {'rate':>14} {'x baseline':>10}")
    for kind in ("detector", "regressor"):
        base_rate = next(r for k, label, r in rows if k == kind and label.startswith("baseline"))
        unit = "img" if kind == "detector" else "crops"
        for k, label, rate in rows:
            if k == kind:
                print(f"{kind:10} {label:70} {rate:6.1f} {unit}/s {rate / base_rate:9.2f}x")


if __name__ == "__main__":
    main()
