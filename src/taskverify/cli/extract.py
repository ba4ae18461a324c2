"""Track the objects and targets in a workspace's recordings.

Learns appearance models from the demonstrations, tracks the image-plane poses, and writes
the 3-D trajectories and the cut-outs that synth composites, for each of the workspace's
tasks (or the one --task names).
"""

from __future__ import annotations

import argparse
import json
import sys

from taskverify.cli.common import add_config_args, config_from_args, int_in
from taskverify.dataset import Workspace
from taskverify.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "extract",
        help="track objects and targets in the demonstrations; write trajectories and cut-outs",
        description=__doc__,
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder (with recordings/)")
    p.add_argument(
        "--task",
        metavar="NAME",
        help="a task of the workspace, a built-in task or a .toml spec file (default: every "
        "task of the workspace)",
    )
    p.add_argument(
        "--workers",
        type=int_in(1, 64),
        metavar="N",
        default=2,
        help="processes, one task each (default: 2)",
    )
    add_config_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.stages import extract

    cfg = config_from_args(args)
    ws = Workspace(args.dir)
    if not ws.root.is_dir():
        raise InputError(ws.root, "workspace folder not found")
    if ws.manifest_path.exists():
        ws.check()
    specs = ws.task_specs([args.task] if args.task else None)
    summary = extract.run(ws, specs, cfg, sys.stderr.isatty(), workers=max(1, args.workers))
    for spec in specs:
        res = summary.details[spec.name]
        state = "up to date" if res["skipped"] else "done"
        print(f"extract {spec.name}: {state} -> {res['folder']}")
        if res.get("accuracy"):
            acc = {
                k: res["accuracy"][k]
                for k in (
                    "position_px",
                    "orientation_rad",
                    "relative_position_mm",
                    "lost_fraction",
                    "frames_per_s",
                )
                if k in res["accuracy"]
            }
            print(f"  accuracy {json.dumps(acc)}")
    return 0
