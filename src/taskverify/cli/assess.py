"""Print the task status of one scene as JSON, or of every frame of a camera stream.

The images are of one scene, one per camera, each named by its camera: CAMERA=FILE. A bare
file is taken only where the model has a single camera (swapped cameras would give another
answer without a word).

With --camera CAMERA=SOURCE for each camera (SOURCE an image, a folder of images sorted by
name, or a video), the model is loaded once and every frame set is assessed in order: one
JSON line per frame on stdout, or in --out FILE.jsonl (written whole at the end), and with
--overlay DIR the drawn detections of each frame as PNG files.

Images are taken as the cameras give them: where the model's calibration has lens
distortion, they are undistorted first. --undistorted says they already are (frames of a
workspace's episodes, which import undistorted).
"""

from __future__ import annotations

import argparse
import json

from taskverify.cli.common import add_success_arg, camera_items, int_in
from taskverify.dataset import read_image
from taskverify.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "assess", help="print the task status of one scene as JSON", description=__doc__
    )
    p.add_argument("model_dir", metavar="MODEL_DIR", help="model folder written by train")
    p.add_argument(
        "images",
        nargs="*",
        metavar="CAMERA=FILE",
        help="an image of the scene from each calibrated camera (a bare FILE for a "
        "single-camera model)",
    )
    p.add_argument(
        "--camera",
        action="append",
        metavar="CAMERA=SOURCE",
        help="a stream instead of one scene: the camera's frames from an image, a folder of "
        "images, a video or BAG:/TOPIC, an image topic of a ROS 1 bag, ROS 2 bag folder or "
        "MCAP file (repeatable, one per camera)",
    )
    p.add_argument(
        "--every",
        type=int_in(1, 100_000),
        default=1,
        metavar="N",
        help="with --camera: assess every N-th frame (default 1)",
    )
    p.add_argument(
        "--out", metavar="FILE", help="with --camera: write the JSON lines to FILE (.jsonl)"
    )
    p.add_argument(
        "--overlay",
        metavar="DIR",
        help="with --camera: write each frame's detections drawn on its images to DIR",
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
    p.add_argument(
        "--undistorted",
        action="store_true",
        help="the images are undistorted already (a workspace's frames); by default they are "
        "undistorted with the model's calibration where it has lens distortion",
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
    undistort = _undistorters(est, task, args.undistorted)
    if args.camera:
        if args.images:
            raise InputError(args.images[0], "give images or --camera streams, not both")
        return _stream(est, args, task, sizes, cams, undistort)
    if not args.images:
        raise InputError("MODEL_DIR", "give an image per camera (CAMERA=FILE) or --camera")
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
        frames[cam] = undistort[cam](read_image(path, size=sizes[cam]))  # errors name the file
    status = est.assess(frames, task=task)
    print(json.dumps(status.to_dict(), indent=1))
    return 0


def _undistorters(est, task: str | None, off: bool) -> dict:
    """Camera name -> the function that undistorts its raw frames (the identity with
    ``off`` or where the calibration has no distortion). A camera's calibration is the one
    of ``task``, else of the first task that has the camera."""
    from taskverify.dataset.undistort import Undistorter

    out = {}
    for t in ([task] if task else []) + sorted(est.cameras):
        for c, cam in est.cameras[t].items():
            if c not in out:
                out[c] = (lambda f: f) if off else Undistorter(cam)
    return out


def _stream(est, args: argparse.Namespace, task: str | None, sizes, cams, undistort) -> int:
    """Assess every frame set of the ``--camera`` sources; one JSON line per frame."""
    from pathlib import Path

    import numpy as np

    from taskverify.dataset import atomic_path, write_image
    from taskverify.dataset.frames import FrameSource, paired_frames
    from taskverify.evaluation.figures import overlay

    sources = {}
    for cam, path in camera_items(args.camera).items():
        if cam not in sizes:
            raise InputError("--camera", f"unknown camera {cam!r}; the model's cameras are {cams}")
        sources[cam] = FrameSource(path, sizes[cam])
    out = Path(args.out) if args.out else None
    if out is not None and not out.parent.is_dir():
        raise InputError(out, "its folder does not exist")
    overlay_dir = Path(args.overlay) if args.overlay else None
    if overlay_dir is not None and overlay_dir.exists() and not overlay_dir.is_dir():
        raise InputError(overlay_dir, "exists and is not a folder")
    lines = []
    for index, names, raw in paired_frames(sources, args.every):
        frames = {c: undistort[c](f) for c, f in raw.items()}
        doc = {"frame": index, "images": names, **est.assess(frames, task=task).to_dict()}
        line = json.dumps(doc)
        if out is None:
            print(line, flush=True)
        else:
            lines.append(line)
        if overlay_dir is not None:
            row = np.hstack([overlay(frames[c], doc, c) for c in sorted(frames)])
            write_image(overlay_dir / f"{index:06d}.png", row)
    if out is not None:
        with atomic_path(out) as tmp:
            tmp.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
    return 0
