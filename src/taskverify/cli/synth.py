"""Composite synthetic training images around the demonstrated trajectories.

Pastes the extracted cut-outs onto backgrounds at poses along each task's trajectories and
writes the images with COCO labels to DIR/synth/annotations.json.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from taskverify.cli.common import add_config_args, config_from_args, int_in
from taskverify.dataset import Workspace


def register(sub) -> None:
    p = sub.add_parser(
        "synth",
        help="composite synthetic training images (COCO) from the extraction outputs",
        description=__doc__,
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder")
    p.add_argument(
        "--task",
        action="append",
        dest="tasks",
        metavar="NAME",
        help="include this task: a task of the workspace, a built-in task or a .toml spec "
        "file (repeatable; default: the workspace's tasks)",
    )
    p.add_argument(
        "--count",
        type=int_in(1, 10_000_000),
        metavar="N",
        default=None,
        help="number of images (default: the profile's)",
    )
    p.add_argument(
        "--preview",
        type=int_in(0, 1000),
        default=0,
        metavar="N",
        help="also write synth/preview.png with N labelled samples",
    )
    p.add_argument("--backgrounds", metavar="IMG_DIR", help="folder of extra background images")
    p.add_argument(
        "--workers",
        type=int_in(1, 64),
        metavar="N",
        default=2,
        help="processes that render the images (default: 2)",
    )
    add_config_args(p)
    p.set_defaults(func=run)


# Bytes per pixel of a composite JPEG on disk, with room to spare.
BYTES_PER_PIXEL = 0.5


def run(args: argparse.Namespace) -> int:
    from taskverify.errors import InputError
    from taskverify.stages import synth

    cfg = config_from_args(args)
    if args.count is not None and args.count < 1:
        raise InputError("--count", f"must be at least 1, got {args.count}")
    ws = Workspace(Path(args.dir))
    ws.check()
    specs = ws.task_specs(args.tasks)
    count = cfg.synth.count if args.count is None else args.count
    w, h = specs[0].cameras[0].width, specs[0].cameras[0].height
    need = int(count * w * h * BYTES_PER_PIXEL)
    free = shutil.disk_usage(ws.root).free
    if need > free:
        raise InputError(
            ws.root, f"{count} images need about {need / 1e6:.0f} MB; {free / 1e6:.0f} MB are free"
        )
    print(
        f"synth: {count} images of {w} x {h} for {', '.join(s.name for s in specs)}, "
        f"about {need / 1e6:.0f} MB"
    )
    summary = synth.run(
        ws,
        specs,
        cfg,
        sys.stderr.isatty(),
        count=args.count,
        backgrounds=args.backgrounds,
        preview=args.preview,
        workers=max(1, args.workers),
    )
    stats = summary.details
    if summary.up_to_date:
        print(f"synth: up to date in {ws.synth}")
    else:
        steady = stats.get("steady_images_per_s")
        rate = f"{stats['images_per_s']:.0f} images/s"
        if steady and stats.get("startup_s") is not None:
            rate += f" ({steady:.0f} /s after {stats['startup_s']:.1f} s of start-up)"
        print(
            f"synth: {stats['images']} images, {stats['annotations']} labels, "
            f"{rate} -> {ws.synth / 'annotations.json'}"
        )
    if args.preview:
        print(f"preview: {ws.synth / 'preview.png'}")
    return 0
