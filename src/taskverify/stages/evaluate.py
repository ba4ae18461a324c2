"""The ``evaluate`` stage: the trained estimator on every held-out evaluation episode, the
results merged into ``DIR/evaluation/metrics.json`` (the protocol is
:func:`taskverify.evaluation.evaluate_workspace`, docs/design.md §7)."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from taskverify.config import Config
from taskverify.dataset import Workspace
from taskverify.stages.base import StageSummary
from taskverify.tasks import TaskSpec


def run(
    workspace: Workspace,
    specs: Sequence[TaskSpec],
    config: Config,
    progress: bool,
    *,
    models: Sequence[str | Path] | None = None,
    estimator_options: Mapping[str, Any] | None = None,
) -> StageSummary:
    """Evaluate the model folders on the evaluation episodes of ``specs``; write metrics.json.

    It always runs (it is cheap, and its result depends on the model). Every folder is
    loaded before any evaluation is written; with several (say, one per training seed),
    metrics.json adds their mean and spread (``over_models``).

    Parameters
    ----------
    workspace, specs, config, progress
        As every stage (:class:`taskverify.stages.base.Stage`); ``config.profile_name`` is
        recorded in metrics.json.
    models : sequence of paths, optional
        The model folders (default ``DIR/models``; ``taskverify evaluate --model``).
    estimator_options : mapping, optional
        Keywords of :meth:`TaskStatusEstimator.load` (``success_source``, thresholds,
        ``approach_gate``) over what the model folders say.

    Returns
    -------
    StageSummary
        ``details``: the whole metrics.json after the merge (docs/design.md §3.2).

    Raises
    ------
    InputError
        A model folder that does not load, a malformed metrics.json, a model not trained
        for one of ``specs``, or a task without evaluation episodes.
    """
    t0 = time.perf_counter()  # imports included
    from taskverify.evaluation import evaluate_workspace
    from taskverify.status import TaskStatusEstimator

    ws = workspace
    folders = [Path(m) for m in (models or [ws.models])]
    estimators = [TaskStatusEstimator.load(f, **(estimator_options or {})) for f in folders]
    doc = evaluate_workspace(
        ws,
        specs,
        estimators=estimators,
        models=folders,
        progress=progress,
        profile=config.profile_name,
    )
    text = ", ".join(f"{t} F1 {v.get('all', math.nan):.2f}" for t, v in doc["success_f1"].items())
    paths = [ws.metrics_json, ws.evaluation / "predictions.json"]
    return StageSummary.since(t0, "evaluate", specs, paths, text, details=doc)
