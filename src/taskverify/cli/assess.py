"""Print the task status of one scene as JSON.

The images are of one scene, one per camera, each named by its camera: CAMERA=FILE. A bare
file is taken only where the model has a single camera (swapped cameras would give another
answer without a word).
"""

from __future__ import annotations

import argparse
import json

from taskverify.cli.common import add_success_arg
from taskverify.dataset import read_image
from taskverify.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "assess", help="print the task status of one scene as JSON", description=__doc__
    )
    p.add_argument("model_dir", metavar="MODEL_DIR", help="model folder written by train")
    p.add_argument(
        "images",
        nargs="+",
        metavar="CAMERA=FILE",
        help="an image of the scene from each calibrated camera (a bare FILE for a "
        "single-camera model)",
    )
    p.add_argument(
        "--task",
        metavar="NAME",
        default=None,
        help="assess this task (default: the one whose classes are detected most confidently)",
    )
    p.add_argument(
        "--device",
        default="cpu",
        help="device of the PyTorch backend: cpu (default), cuda or cuda:N",
    )
    add_success_arg(p)
    p.add_argument(
        "--backend",
        choices=("auto", "torch", "onnx"),
        default="auto",
        help="onnx: the graphs of `taskverify export`; auto (default): onnx on the CPU when "
        "the model folder has an export of its current weights, else torch",
    )
    p.set_defaults(func=run)


def check_device(device: str) -> str:
    """``cpu``, ``cuda`` or ``cuda:N`` that this machine has, else an InputError naming
    ``--device``."""
    import re

    m = re.fullmatch(r"cuda(?::(\d+))?", device)
    if device == "cpu":
        return device
    if not m:
        raise InputError("--device", f"expected cpu, cuda or cuda:N, got {device!r}")
    import torch

    if not torch.cuda.is_available():
        raise InputError("--device", f"{device}: no CUDA device on this machine")
    if m.group(1) is not None and int(m.group(1)) >= torch.cuda.device_count():
        raise InputError(
            "--device", f"{device}: this machine has {torch.cuda.device_count()} CUDA device(s)"
        )
    return device


def run(args: argparse.Namespace) -> int:
    from taskverify.status import TaskStatusEstimator

    device = check_device(args.device)
    est = TaskStatusEstimator.load(
        args.model_dir, device=device, backend=args.backend, success_source=args.success
    )
    cams = sorted({c for t in est.cameras.values() for c in t})
    task = args.task
    if task is not None and task not in est.specs:
        raise InputError("--task", f"unknown task {task!r}; the model knows {sorted(est.specs)}")
    sizes = {c: cam.size for t in est.cameras.values() for c, cam in t.items()}
    frames = {}
    for item in args.images:
        cam, sep, path = item.partition("=")
        if not sep:
            if len(cams) != 1 or len(args.images) != 1:
                raise InputError(
                    item,
                    f"name the camera of each image as CAMERA=FILE (the model's cameras: "
                    f"{', '.join(cams)})",
                )
            cam, path = cams[0], item
        if cam not in sizes:
            raise InputError(item, f"unknown camera {cam!r}; the model's cameras are {cams}")
        if cam in frames:
            raise InputError(item, f"camera {cam!r} given twice")
        frames[cam] = read_image(path, size=sizes[cam])  # errors name the file
    status = est.assess(frames, task=task)
    print(json.dumps(status.to_dict(), indent=1))
    return 0
