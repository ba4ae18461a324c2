"""The whole pipeline, stage by stage, for a set of tasks (what ``taskverify demo`` runs).

Each stage is resumable (it skips work whose outputs exist for the same config), so running
the pipeline again after an interruption continues where it stopped. The time each stage
took is written under ``timing_s`` in ``evaluation/metrics.json``.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from taskverify.config import Config
from taskverify.dataset import Workspace
from taskverify.tasks import BUILTIN_TASKS, TaskSpec

STAGES = ("record", "extract", "synth", "train", "evaluate", "guide", "report")
UP_TO_DATE = "up to date"  # what a stage that had nothing to do returns


def run_pipeline(
    out: str | os.PathLike,
    cfg: Config,
    tasks: Sequence[str] = BUILTIN_TASKS,
    stages: Sequence[str] = STAGES,
    log: Callable[[str], None] = print,
    progress: bool | None = None,
) -> dict[str, float]:
    """Run ``stages`` in order into workspace ``out``; returns seconds per stage."""
    from taskverify.dataset.metrics_file import update_metrics

    progress = sys.stderr.isatty() if progress is None else progress
    ws = Workspace(Path(out))
    ws.create(profile=cfg.profile_name, seed=cfg.seed)
    specs = ws.task_specs(list(tasks))  # a task the workspace keeps is its own copy
    timing: dict[str, float] = {}
    for stage in stages:
        if stage not in STAGES:
            raise ValueError(f"unknown stage {stage!r}; stages are {STAGES}")
        log(f"[{stage}] ...")
        t0 = time.perf_counter()
        summary = _STAGE_FUNCS[stage](ws, specs, cfg, progress)
        seconds = time.perf_counter() - t0
        log(f"[{stage}] {summary} ({seconds:.1f} s)")
        if summary != UP_TO_DATE:  # keep the time of the run that did the work
            timing[stage] = seconds
        if (timing and ws.metrics_json.exists()) or stage == "evaluate":
            update_metrics(ws.metrics_json, profile=cfg.profile_name, timing_s=timing)
    return timing


def _record(ws: Workspace, specs: list[TaskSpec], cfg: Config, progress: bool) -> str:
    from taskverify.world.record import record_task

    parts, work = [], False
    for spec in specs:
        s = record_task(ws, spec, cfg.record, seed=cfg.seed, progress=progress)
        work |= s.recorded > 0
        parts.append(
            f"{spec.name}: {s.recorded} episodes recorded, {s.skipped} kept ({s.frames} frames)"
        )
    return "; ".join(parts) if work else UP_TO_DATE


def _extract(ws: Workspace, specs: list[TaskSpec], cfg: Config, progress: bool) -> str:
    from taskverify.stages.extract import extract_tasks

    parts, work = [], False
    for spec, r in zip(specs, extract_tasks(ws, specs, cfg, workers=2), strict=True):
        work |= not r.get("skipped")
        acc = r.get("accuracy") or {}
        parts.append(
            f"{spec.name}: {'up to date' if r.get('skipped') else 'done'}"
            + (
                f" (position {acc['position_px']:.1f} px, relative "
                f"{acc['relative_position_mm']:.1f} mm)"
                if acc
                else ""
            )
        )
    return "; ".join(parts) if work else "up to date"


def _synth(ws: Workspace, specs: list[TaskSpec], cfg: Config, progress: bool) -> str:
    from taskverify.synth import synth_stage

    s = synth_stage(ws, specs, cfg.synth, seed=cfg.seed, preview=16, progress=progress)
    return (
        "up to date"
        if s.get("skipped")
        else (f"{s['images']} images, {s['annotations']} labels ({s['images_per_s']:.0f} images/s)")
    )


def _train(ws: Workspace, specs: list[TaskSpec], cfg: Config, progress: bool) -> str:
    from taskverify.stages import train

    return train.run(ws, specs, cfg, progress).text


def _evaluate(ws: Workspace, specs: list[TaskSpec], cfg: Config, progress: bool) -> str:
    from taskverify.evaluation import evaluate_workspace

    doc = evaluate_workspace(ws, specs, progress=progress, profile=cfg.profile_name)
    # (evaluation always runs: it is cheap and its result depends on the model)
    return ", ".join(
        f"{t} F1 {v.get('all', float('nan')):.2f}" for t, v in doc["success_f1"].items()
    )


def _guide(ws: Workspace, specs: list[TaskSpec], cfg: Config, progress: bool) -> str:
    from taskverify.control.trials import GUIDED_TASKS, run_guidance

    guided = [s for s in specs if s.name in GUIDED_TASKS]
    if not guided:
        return "no guided task"
    stats: dict[str, int] = {}
    out = run_guidance(ws, guided, cfg, progress=progress, stats=stats)
    parts = ["up to date"] if stats.get("ran") == 0 else []
    for task, conds in out.items():
        for cond, s in conds.items():
            closed = f"{s['successes']}/{s['trials']}"
            opened = f"{s['open_loop_successes']}/{s['open_loop_trials']}"
            parts.append(f"{task} {cond} {closed} (open loop {opened})")
    return ", ".join(parts) or "no trials"


def _report(ws: Workspace, specs: list[TaskSpec], cfg: Config, progress: bool) -> str:
    from taskverify.evaluation.report import write_report

    return str(write_report(ws, [s.name for s in specs]))


_STAGE_FUNCS = {
    "record": _record,
    "extract": _extract,
    "synth": _synth,
    "train": _train,
    "evaluate": _evaluate,
    "guide": _guide,
    "report": _report,
}
