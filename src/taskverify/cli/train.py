"""Train the models on a workspace's synthetic images.

Trains the detector, the pose regressor and the success verifier, fits a ProMP per task to
the demonstrated trajectories, and writes the model folder DIR/models (what assess,
evaluate, guide and export load).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from taskverify.cli.common import add_config_args, config_from_args
from taskverify.dataset import Workspace


def register(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train the detector, the pose regressor and the success verifier",
        description=__doc__,
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder")
    p.add_argument(
        "--task",
        action="append",
        dest="tasks",
        metavar="NAME",
        help="a task the model covers: a task of the workspace, a built-in task or a .toml "
        "spec file (repeatable; default: the workspace's tasks)",
    )
    add_config_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.stages import train

    cfg = config_from_args(args)
    ws = Workspace(Path(args.dir))
    ws.check()
    specs = ws.task_specs(args.tasks)
    t = cfg.train
    print(
        f"train: detector {t.detector_iterations} steps of {t.detector_batch} images, "
        f"regressor {t.regressor_iterations} steps of {t.regressor_batch} crops, verifier "
        f"{t.verifier_steps} steps, for {', '.join(s.name for s in specs)} "
        f"({cfg.profile_name} profile; done work is skipped)"
    )
    summary = train.run(ws, specs, cfg, sys.stderr.isatty())
    if summary.up_to_date:
        print(f"train: up to date in {ws.models}")
    else:
        print(f"train: {summary.text} -> {ws.models}")  # the seconds of each network
    return 0
