"""The ``guide`` stage: robot trials in the simulator, closed-loop guidance beside the
open-loop baseline (:func:`taskverify.control.trials.run_guidance`); each trial a JSON line
in ``DIR/guidance/<task>/<condition>.jsonl``, the success rates in metrics.json."""

from __future__ import annotations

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
    conditions: Sequence[str] | None = None,
    trials: int | None = None,
    open_loop_only: bool = False,
    oracle: bool = False,
    pixel_noise: float = 1.0,
    log: Callable[[str], None] | None = None,
) -> StageSummary:
    """Run the robot trials of ``specs`` (resumable per trial); none without a task.

    ``config.guide`` drives the loop and sets the trials per task and condition,
    ``config.seed`` the trials' seeds.

    Parameters
    ----------
    workspace, specs, config, progress
        As every stage (:class:`taskverify.stages.base.Stage`).
    conditions : sequence of str, optional
        Scene conditions (default: each task's
        :func:`~taskverify.control.trials.guided_conditions`; ``taskverify guide
        --condition``).
    trials : int, optional
        Per task and condition (default ``config.guide.trials``; ``--trials``).
    open_loop_only : bool
        Only the open-loop baseline (``--open-loop``).
    oracle : bool
        A ground-truth estimator with ``pixel_noise`` (pixels) instead of the model
        (``--oracle``; results under ``DIR/guidance/oracle``).
    log : callable, optional
        Receives a line before each condition's trials and one per finished condition.

    Returns
    -------
    StageSummary
        ``details``: task -> condition -> the summary merged into metrics.json (under
        ``guidance``, or ``guidance_oracle``).
    """
    t0 = time.perf_counter()  # imports included
    from taskverify.control.trials import run_guidance

    paths = [workspace.root / "guidance" / ("oracle" if oracle else "")]
    if not specs:
        return StageSummary.since(t0, "guide", specs, (), "no guided task")
    stats: dict[str, int] = {}
    out = run_guidance(
        workspace,
        specs,
        config,
        conditions=conditions,
        trials=trials,
        modes=("open",) if open_loop_only else ("closed", "open"),
        oracle=oracle,
        pixel_noise=pixel_noise,
        progress=progress,
        log=log,
        stats=stats,
    )
    lines = [
        f"{task} {cond} {s['successes']}/{s['trials']} "
        f"(open loop {s['open_loop_successes']}/{s['open_loop_trials']})"
        for task, conds in out.items()
        for cond, s in conds.items()
    ]
    nothing_ran = stats.get("ran") == 0
    text = ", ".join(([UP_TO_DATE] if nothing_ran else []) + lines) or "no trials"
    return StageSummary.since(
        t0,
        "guide",
        specs,
        paths,
        text,
        up_to_date=nothing_ran and not lines,
        details=out,
    )
