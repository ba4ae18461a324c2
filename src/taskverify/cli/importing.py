"""Import an episode from your own cameras: each camera's frames from a folder of images
(sorted by name) or a video, paired frame by frame, written into DIR/recordings/TASK/KIND/
in the format every stage reads.

The calibration DIR/recordings/TASK/cameras.json must be there first (every frame is checked
against its camera's size). Give one --camera CAMERA=SOURCE for each of its cameras. A
re-run skips an episode already imported. Then mark the parts in frame 0 of each
demonstration with taskverify annotate.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from taskverify.cli.common import camera_items, float_in, int_in


def register(sub) -> None:
    p = sub.add_parser(
        "import", help="import an episode from your cameras' image folders or videos",
        description=__doc__,
    )  # fmt: skip
    p.add_argument("dir", metavar="DIR", help="workspace folder")
    p.add_argument("--task", required=True, metavar="NAME",
                   help="a task of the workspace, a built-in task or a .toml spec file "
                   "(kept in the workspace as DIR/tasks/NAME.toml)")  # fmt: skip
    p.add_argument(
        "--kind", required=True, choices=("demo", "success", "eval"), help="what the episode is"
    )
    p.add_argument("--instance", required=True, metavar="NAME", help="the spec's instance shown")
    p.add_argument(
        "--camera",
        action="append",
        required=True,
        metavar="CAMERA=SOURCE",
        help="a camera's frames: a folder of images, a video, or BAG:/TOPIC, an image topic "
        "of a ROS 1 bag, ROS 2 bag folder or MCAP file (repeatable, one per camera)",
    )
    p.add_argument("--name", metavar="NAME", help="the episode's folder (default: from SOURCE)")
    p.add_argument("--every", type=int_in(1, 100_000), default=1, metavar="N",
                   help="take every N-th frame (default 1)")  # fmt: skip
    p.add_argument("--start", type=int_in(0, 10**9), default=0, metavar="N",
                   help="first frame taken (default 0)")  # fmt: skip
    p.add_argument("--stop", type=int_in(1, 10**9), default=None, metavar="N",
                   help="frame to stop before (default: the end)")  # fmt: skip
    p.add_argument("--fps", type=float_in(1e-3, 1e5), default=10.0, metavar="HZ",
                   help="frames per second of the sources (default 10)")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.dataset import Workspace
    from taskverify.dataset.importing import import_episode
    from taskverify.errors import InputError

    ws = Workspace(args.dir)
    if ws.root.exists() and not ws.root.is_dir():
        raise InputError(ws.root, "workspace path exists and is not a folder")
    spec = ws.task_spec(args.task)  # the workspace's copy once it keeps the task
    sources = camera_items(args.camera)
    name = args.name or Path(next(iter(sources.values()))).stem
    s = import_episode(
        ws, spec, args.kind, args.instance, sources, name, every=args.every,
        start=args.start, stop=args.stop, fps=args.fps, progress=sys.stderr.isatty(),
    )  # fmt: skip
    if s.skipped:
        print(f"import: {s.folder} is already imported")
    else:
        print(f"import: {s.frames} frames -> {s.folder}")
    return 0
