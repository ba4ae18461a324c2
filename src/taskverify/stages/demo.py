"""What ``taskverify demo`` runs: the stages in order, for a set of tasks, into one
workspace.

Each stage is resumable (it skips work whose outputs exist for the same config), so
running the demo again after an interruption continues where it stopped. The time each
stage took is written under ``timing_s`` in ``evaluation/metrics.json``.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from taskverify.config import Config
from taskverify.dataset import Workspace
from taskverify.stages import STAGES
from taskverify.tasks import BUILTIN_TASKS, TaskSpec

# The stages' own options in the demo: synth draws a preview sheet of 16 samples.
OPTIONS: dict[str, dict[str, Any]] = {"synth": {"preview": 16}}


def run_demo(
    out: str | os.PathLike,
    cfg: Config,
    tasks: Sequence[str] = BUILTIN_TASKS,
    stages: Sequence[str] = tuple(STAGES),
    log: Callable[[str], None] = print,
    progress: bool | None = None,
) -> dict[str, float]:
    """Run ``stages`` in order into workspace ``out``; returns seconds per stage.

    ``log`` gets two lines per stage: ``[stage] ...`` as it starts and ``[stage] TEXT (S
    s)`` when it is done (:attr:`StageSummary.text`). A stage that was up to date keeps out
    of the returned times, so that metrics.json keeps those of the run that did the work.
    Guidance runs for the tasks the paper guides (``control.trials.GUIDED_TASKS``) only.

    Raises
    ------
    ValueError
        An unknown stage name.
    InputError
        As the stages raise it.
    """
    from taskverify.control.trials import GUIDED_TASKS
    from taskverify.dataset.metrics_file import update_metrics

    progress = sys.stderr.isatty() if progress is None else progress
    ws = Workspace(Path(out))
    ws.create(profile=cfg.profile_name, seed=cfg.seed)
    specs = ws.task_specs(list(tasks))  # a task the workspace keeps is its own copy
    timing: dict[str, float] = {}
    for stage in stages:
        if stage not in STAGES:
            raise ValueError(f"unknown stage {stage!r}; stages are {tuple(STAGES)}")
        log(f"[{stage}] ...")
        these: list[TaskSpec] = specs
        if stage == "guide":
            these = [s for s in specs if s.name in GUIDED_TASKS]
        summary = STAGES[stage](ws, these, cfg, progress, **OPTIONS.get(stage, {}))
        log(f"[{stage}] {summary.text} ({summary.seconds:.1f} s)")
        if not summary.up_to_date:  # keep the time of the run that did the work
            timing[stage] = summary.seconds
        if (timing and ws.metrics_json.exists()) or stage == "evaluate":
            update_metrics(ws.metrics_json, profile=cfg.profile_name, timing_s=timing)
    return timing
