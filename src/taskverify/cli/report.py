"""Rebuild a workspace's report from its evaluation results.

Writes DIR/report: index.html, report.md and the figures.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from taskverify.dataset import Workspace


def register(sub) -> None:
    p = sub.add_parser("report", help="write the HTML/Markdown report", description=__doc__)
    p.add_argument("dir", metavar="DIR", help="workspace folder (with evaluation results)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.config import Config
    from taskverify.stages import report

    ws = Workspace(Path(args.dir))
    ws.check()
    print(f"report: {report.run(ws, (), Config(), False).text}")  # every task evaluated
    return 0
