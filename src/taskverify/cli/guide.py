"""Robot trials in the simulator: closed-loop guidance beside the open-loop baseline.

The closed loop (the estimator, the ProMP and inverse kinematics) and the open-loop plan
run under the same camera calibration error. Each trial is a JSON line in
DIR/guidance/TASK/CONDITION.jsonl; the success rates go into DIR/evaluation/metrics.json
under "guidance".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from taskverify.cli.common import add_config_args, config_from_args, float_in, int_in


def register(sub) -> None:
    p = sub.add_parser(
        "guide", help="robot trials: closed-loop guidance vs open loop", description=__doc__
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder (with a trained model)")
    p.add_argument(
        "--task",
        action="append",
        dest="tasks",
        metavar="NAME",
        help="guide this task: a task of the workspace, a built-in task or a .toml spec file "
        "(repeatable; default: the workspace's tasks, less the toolbox, which the paper does "
        "not guide)",
    )
    p.add_argument(
        "--trials",
        type=int_in(0, 10_000),
        metavar="N",
        default=None,
        help="trials per task and condition (default: the profile's)",
    )
    p.add_argument(
        "--condition",
        action="append",
        dest="conditions",
        metavar="C",
        help="scene condition: same, background, novel or camera (repeatable; default: "
        "insertion in same, background and novel, plier_strip in camera)",
    )
    p.add_argument(
        "--open-loop",
        action="store_true",
        help="run only the open-loop baseline (the plan from the miscalibrated prior, no camera)",
    )
    p.add_argument(
        "--oracle",
        action="store_true",
        help="developer option: a ground-truth estimator (with pixel noise) instead of the "
        "model; results under DIR/guidance/oracle and metrics key guidance_oracle",
    )
    p.add_argument(
        "--pixel-noise",
        type=float_in(0.0, 1000.0),
        default=1.0,
        metavar="PX",
        help="with --oracle: noise of the image centres, pixels (default 1)",
    )
    add_config_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.control.trials import check_guide_config, default_guided_tasks
    from taskverify.dataset import Workspace
    from taskverify.stages import guide

    cfg = config_from_args(args)
    check_guide_config(cfg.guide, "--set")  # the loop's settings before the tasks are read
    ws = Workspace(Path(args.dir))
    if ws.manifest_path.exists():
        ws.check()  # a workspace of another version is refused before its tasks are read
    specs = [ws.task_spec(t) for t in args.tasks] if args.tasks else default_guided_tasks(ws)
    guide.run(
        ws,
        specs,
        cfg,
        sys.stderr.isatty(),
        conditions=args.conditions,
        trials=args.trials,
        open_loop_only=args.open_loop,
        oracle=args.oracle,
        pixel_noise=args.pixel_noise,
        log=print,
    )
    return 0
