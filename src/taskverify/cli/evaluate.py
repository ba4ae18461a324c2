"""``taskverify evaluate DIR``: the estimator on the held-out evaluation episodes; Tables I-III
into ``DIR/evaluation/metrics.json``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from taskverify.cli.common import add_success_arg
from taskverify.dataset import Workspace
from taskverify.tasks import BUILTIN_TASKS, load_task


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate", help="evaluate the trained estimator (Tables I-III)", description=__doc__
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder")
    p.add_argument(
        "--task", action="append", dest="tasks", metavar="NAME", help="evaluate only this task"
    )
    p.add_argument(
        "--model",
        action="append",
        dest="models",
        metavar="MODEL_DIR",
        help="model folder to evaluate (default DIR/models); given several times (say, one "
        "per training seed), each is evaluated and metrics.json adds their mean and spread",
    )
    add_success_arg(p)
    p.add_argument(
        "--no-approach-gate",
        action="store_true",
        help="believe success claims short of the learned goal (the gate off)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.evaluation import evaluate_workspace
    from taskverify.status import TaskStatusEstimator

    ws = Workspace(Path(args.dir))
    ws.check()
    specs = [load_task(t) for t in (args.tasks or BUILTIN_TASKS)]
    folders = [Path(m) for m in (args.models or [ws.models])]
    kw = {"approach_gate": False} if args.no_approach_gate else {}
    estimators = [
        TaskStatusEstimator.load(f, success_source=args.success, **kw) for f in folders
    ]  # every folder loads before any evaluation is written
    doc = evaluate_workspace(
        ws, specs, estimators=estimators, models=folders, progress=sys.stderr.isatty()
    )
    for spec in specs:
        f1 = doc["success_f1"].get(spec.name, {})
        pe = doc["position_error_px"].get(spec.name, {}).get("all", {})
        oe = doc["orientation_error_rad"].get(spec.name, {}).get("all")
        print(
            f"{spec.name}: F1 learned {f1.get('learned', float('nan')):.3f} novel "
            f"{f1.get('novel', float('nan')):.3f} | position px detector "
            f"{pe.get('detector', float('nan')):.1f} regression "
            f"{pe.get('regression', float('nan')):.1f} | orientation rad "
            f"{float('nan') if oe is None else oe:.3f}"
        )
    print(f"metrics: {ws.metrics_json}")
    return 0
