"""The ``report`` stage: ``DIR/report/`` (index.html, report.md and the figures) from the
evaluation results (:func:`taskverify.evaluation.report.write_report`)."""

from __future__ import annotations

import time
from collections.abc import Sequence

from taskverify.config import Config
from taskverify.dataset import Workspace
from taskverify.stages.base import StageSummary
from taskverify.tasks import TaskSpec


def run(
    workspace: Workspace, specs: Sequence[TaskSpec], config: Config, progress: bool
) -> StageSummary:
    """Write the report of ``specs``; with no specs, of every task in metrics.json.

    The report is rebuilt every time (from metrics.json and predictions.json) and swapped
    in whole. ``config`` and ``progress`` are not used.

    Returns
    -------
    StageSummary
        ``text`` and ``paths``: the report's ``index.html``.

    Raises
    ------
    InputError
        No metrics.json, or a malformed metrics.json or predictions.json.
    """
    t0 = time.perf_counter()  # imports included
    from taskverify.evaluation.report import write_report

    html = write_report(workspace, [s.name for s in specs])
    return StageSummary.since(t0, "report", specs, [html], str(html))
