"""Run every stage, in order, for the built-in simulated tasks.

Record, extract, synth, train, evaluate, guide (robot trials) and report into one workspace
(--out DIR, default runs/demo), with the quick profile unless --profile paper is given
(the paper's sizes: hours rather than minutes). Resumable: re-running skips the
stages already finished with the same config. Ends with DIR/evaluation/metrics.json and the
report DIR/report/index.html.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from taskverify.cli.common import add_config_args, config_from_args
from taskverify.config import Config
from taskverify.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "demo", help="run every stage on the built-in simulated tasks", description=__doc__
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="deprecated: the same as --profile quick, which is now the default",
    )
    p.add_argument(
        "--out", metavar="DIR", default="runs/demo", help="workspace folder (default runs/demo)"
    )
    p.add_argument(
        "--task",
        action="append",
        dest="tasks",
        metavar="NAME",
        help="run only this task (repeatable; default: the three built-in tasks)",
    )
    p.add_argument(
        "--stages",
        metavar="LIST",
        default=None,
        help="comma-separated subset of record,extract,synth,train,evaluate,guide,report "
        "(default: all, in that order)",
    )
    add_config_args(p)
    p.set_defaults(func=run)


def demo_config(args: argparse.Namespace) -> Config:
    """The config of the options: the quick profile unless ``--profile`` or ``--config``
    names another (``--quick``, kept for old scripts, says quick too)."""
    if args.quick:
        if args.profile not in (None, "quick"):
            raise InputError("--quick", f"conflicts with --profile {args.profile}")
        args.profile = "quick"
    return config_from_args(args)


def run(args: argparse.Namespace) -> int:
    from taskverify.stages import STAGES
    from taskverify.stages.demo import run_demo
    from taskverify.tasks import BUILTIN_TASKS

    cfg = demo_config(args)
    stages = (
        tuple(STAGES) if args.stages is None else tuple(s.strip() for s in args.stages.split(","))
    )
    for s in stages:
        if s not in STAGES:
            raise InputError("--stages", f"unknown stage {s!r}; stages are {', '.join(STAGES)}")
    timing = run_demo(Path(args.out), cfg, args.tasks or BUILTIN_TASKS, stages)
    total = sum(timing.values())
    print(
        f"demo ({cfg.profile_name} profile) finished in {total:.0f} s: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in timing.items())
    )
    out = Path(args.out)
    for name, path in (
        ("metrics", out / "evaluation" / "metrics.json"),
        ("report", out / "report" / "index.html"),
    ):
        if path.is_file():
            print(f"{name}: {path}")
    return 0
