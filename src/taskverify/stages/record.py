"""The ``record`` stage: simulated demonstrations, success captures and evaluation episodes
of each task into ``DIR/recordings/<task>/`` (:func:`taskverify.world.record.record_task`)."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence

from taskverify.config import Config
from taskverify.dataset import Workspace
from taskverify.stages.base import UP_TO_DATE, StageSummary
from taskverify.tasks import TaskSpec


def run(
    workspace: Workspace,
    specs: Sequence[TaskSpec],
    config: Config,
    progress: bool,
    *,
    condition: str | None = None,
    backgrounds: str | os.PathLike | tuple[str, ...] = (),
    log: Callable[[str], None] | None = None,
) -> StageSummary:
    """Record every episode of each task under one condition (resumable per episode).

    ``config.record`` sets the frame counts and image settings (``taskverify record
    --episodes N`` is ``record.eval_episodes_per_instance``), ``config.seed`` the run's seed.

    Parameters
    ----------
    workspace, specs, config, progress
        As every stage (:class:`taskverify.stages.base.Stage`).
    condition : str, optional
        ``same``, ``background``, ``novel`` or ``camera`` (default ``config.record.condition``).
    backgrounds : folder or tuple of image paths
        Table-cloth images for the ``background`` and ``novel`` conditions.
    log : callable, optional
        Receives one line per task with the size of its work before it starts.

    Returns
    -------
    StageSummary
        ``details``: task name -> :class:`~taskverify.world.record.RecordSummary`.

    Raises
    ------
    InputError
        As :func:`~taskverify.world.record.record_task`, before anything is written.
    """
    t0 = time.perf_counter()  # imports included
    from taskverify.world.record import record_task

    done = {}
    for spec in specs:
        done[spec.name] = record_task(
            workspace,
            spec,
            config.record,
            condition=condition,
            backgrounds=backgrounds,
            seed=config.seed,
            progress=progress,
            announce=log,
        )
    work = any(s.recorded > 0 for s in done.values())
    text = "; ".join(
        f"{task}: {s.recorded} episodes recorded, {s.skipped} kept ({s.frames} frames)"
        for task, s in done.items()
    )
    return StageSummary.since(
        t0,
        "record",
        specs,
        [workspace.recordings(s.name) for s in specs],
        text if work else UP_TO_DATE,
        up_to_date=not work,
        details=done,
    )
