"""Print the task status of one scene as JSON.

The images are of one scene, one per camera: CAMERA=FILE, or bare files in the order of the
model's calibrated cameras.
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
    p.add_argument("images", nargs="+", metavar="IMAGE", help="an image file, or CAMERA=FILE")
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


def run(args: argparse.Namespace) -> int:
    from taskverify.status import TaskStatusEstimator

    est = TaskStatusEstimator.load(
        args.model_dir, device=args.device, backend=args.backend, success_source=args.success
    )
    cams = sorted({c for t in est.cameras.values() for c in t})
    task = args.task
    if task is not None and task not in est.specs:
        raise InputError("--task", f"unknown task {task!r}; the model knows {sorted(est.specs)}")
    order = list(next(iter(est.cameras.values())).keys()) if est.cameras else cams
    sizes = {c: cam.size for t in est.cameras.values() for c, cam in t.items()}
    frames = {}
    for i, item in enumerate(args.images):
        cam, sep, path = item.partition("=")
        if not sep:
            if i >= len(order):
                raise InputError(item, f"more images than calibrated cameras {order}")
            cam, path = order[i], item
        if cam not in sizes:
            raise InputError(item, f"unknown camera {cam!r}; the model's cameras are {cams}")
        if cam in frames:
            raise InputError(item, f"camera {cam!r} given twice")
        frames[cam] = read_image(path, size=sizes[cam])  # errors name the file
    status = est.assess(frames, task=task)
    print(json.dumps(status.to_dict(), indent=1))
    return 0
