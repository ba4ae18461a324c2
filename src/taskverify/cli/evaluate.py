"""``taskverify evaluate DIR``: the estimator on the held-out evaluation episodes; Tables I-III
into ``DIR/evaluation/metrics.json``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from taskverify.dataset import Workspace
from taskverify.tasks import BUILTIN_TASKS, load_task


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate", help="evaluate the trained estimator (Tables I-III)", description=__doc__
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder")
    p.add_argument("--task", action="append", dest="tasks", metavar="NAME")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.evaluation import evaluate_workspace

    ws = Workspace(Path(args.dir))
    ws.check()
    specs = [load_task(t) for t in (args.tasks or BUILTIN_TASKS)]
    doc = evaluate_workspace(ws, specs, progress=sys.stderr.isatty())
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
