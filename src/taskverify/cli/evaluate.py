"""Evaluate the trained estimator on a workspace's held-out evaluation episodes.

Writes the success F1 and the position and orientation errors (the paper's Tables I-III)
to DIR/evaluation/metrics.json. The profile is the workspace's unless --profile or a
--config file's profile names another; the status section of the config (--set
status.FIELD=VALUE or a [status] table) overrides what the model folder says.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from taskverify.cli.common import add_config_args, add_success_arg, config_from_args, fields_set
from taskverify.config import Config
from taskverify.dataset import Workspace

# status.FIELD -> the TaskStatusEstimator.load keyword it sets
STATUS_KEYWORDS = {
    "success_source": "success_source",
    "success_threshold": "success_threshold",
    "detection_threshold": "detection_threshold",
}


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate",
        help="evaluate the trained estimator on the held-out episodes (Tables I-III)",
        description=__doc__,
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder (with a trained model)")
    p.add_argument(
        "--task",
        action="append",
        dest="tasks",
        metavar="NAME",
        help="evaluate only this task: a task of the workspace, a built-in task or a .toml "
        "spec file (repeatable; default: the workspace's tasks)",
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
    add_config_args(
        p,
        profile_default_help="the workspace's",
        seed=False,
        set_help="override one config field (repeatable); the status section is what applies "
        "here, e.g. --set status.success_threshold=0.6",
    )
    p.set_defaults(func=run)


def evaluation_config(args: argparse.Namespace, recorded: dict[str, Any]) -> Config:
    """The config of ``args`` on top of the workspace's profile (``recorded``: its
    workspace.json) where the options name none."""
    profile = recorded.get("profile")
    args.default_profile = profile if isinstance(profile, str) else "quick"
    return config_from_args(args)


def estimator_options(args: argparse.Namespace, cfg: Config) -> dict[str, Any]:
    """``TaskStatusEstimator.load`` keywords: the status fields the options set (the rest
    are the model folder's), ``--success`` over ``status.success_source``."""
    kw = {
        STATUS_KEYWORDS[name]: getattr(cfg.status, name)
        for name in sorted(fields_set(args, "status"))
        if name in STATUS_KEYWORDS
    }
    if args.success is not None:
        kw["success_source"] = args.success
    if args.no_approach_gate:
        kw["approach_gate"] = False
    return kw


def run(args: argparse.Namespace) -> int:
    from taskverify.stages import evaluate

    ws = Workspace(Path(args.dir))
    cfg = evaluation_config(args, ws.check())
    specs = ws.task_specs(args.tasks)
    doc = evaluate.run(
        ws,
        specs,
        cfg,
        sys.stderr.isatty(),
        models=args.models,
        estimator_options=estimator_options(args, cfg),
    ).details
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
