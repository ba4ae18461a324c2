"""``taskverify demo``: every stage that exists, in order, for the built-in tasks."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from taskverify.config import Config
from taskverify.dataset import Workspace
from taskverify.tasks import BUILTIN_TASKS, load_task


def register(sub) -> None:
    p = sub.add_parser("demo", help="run every stage on the built-in simulated tasks",
                       description=__doc__)
    p.add_argument("--quick", action="store_true", help="quick profile (minutes on a CPU)")
    p.add_argument("--out", default="runs/demo", help="workspace folder (default runs/demo)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = Config.profile("quick" if args.quick else "paper", seed=args.seed)
    ws = Workspace(Path(args.out))
    ws.create(profile=cfg.profile_name, seed=cfg.seed)
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    specs = [load_task(name) for name in BUILTIN_TASKS]
    timing["specs"] = time.perf_counter() - t0
    for spec in specs:
        print(f"task {spec.name}: {len(spec.instances)} instances, "
              f"classes {spec.detector_classes}")
    print(f"workspace: {ws.root} (stages available so far: specs)")
    return 0
