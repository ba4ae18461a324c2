"""The ``extract`` stage: appearance models, tracking, trajectories and cut-outs per task.

Reads ``DIR/recordings/<task>/`` and writes ``DIR/extraction/<task>/`` (the format is in
:mod:`taskverify.extraction`). The only labels it reads are the user's annotation: the
label mask of frame 0 of each demonstration (object, target) and of the first frame of
the first success capture of each instance (their union, the completed assembly). Ground
truth is read by :mod:`taskverify.extraction.accuracy` alone, after the estimates are made.
Tasks are independent (own folder, own seeded generators per episode) and run in worker
processes side by side.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

from taskverify.config import Config, ExtractConfig, config_hash
from taskverify.dataset import Episode, Workspace, find_episodes, read_cameras, write_json
from taskverify.errors import InputError
from taskverify.stages.base import UP_TO_DATE, StageSummary
from taskverify.tasks import TaskSpec, load_task

_QUIET = False  # set in worker processes of extract_tasks: no progress bars of their own


def run(
    workspace: Workspace,
    specs: Sequence[TaskSpec],
    config: Config,
    progress: bool,
    *,
    workers: int = 2,
) -> StageSummary:
    """Extract every task of ``specs`` (resumable per task), in up to ``workers`` processes.

    Parameters
    ----------
    workspace, specs, config, progress
        As every stage (:class:`taskverify.stages.base.Stage`); ``config.extract`` is read.
    workers : int
        Processes, one task each (``taskverify extract --workers``).

    Returns
    -------
    StageSummary
        ``details``: task name -> :func:`extract_task`'s result.

    Raises
    ------
    InputError
        No recordings for a task, a missing calibration or a missing model-view mask.
    """
    t0 = time.perf_counter()
    results = extract_tasks(workspace, specs, config, workers, progress)
    parts = []
    for spec, r in zip(specs, results, strict=True):
        acc = r.get("accuracy") or {}
        parts.append(
            f"{spec.name}: {UP_TO_DATE if r.get('skipped') else 'done'}"
            + (
                f" (position {acc['position_px']:.1f} px, relative "
                f"{acc['relative_position_mm']:.1f} mm)"
                if acc
                else ""
            )
        )
    work = not all(r.get("skipped") for r in results)
    return StageSummary.since(
        t0,
        "extract",
        specs,
        [workspace.extraction(s.name) for s in specs],
        "; ".join(parts) if work else UP_TO_DATE,
        up_to_date=not work,
        details={s.name: r for s, r in zip(specs, results, strict=True)},
    )


def _progress(total: int, desc: str, progress: bool | None):
    from tqdm import tqdm

    show = sys.stderr.isatty() if progress is None else progress
    return tqdm(total=total, desc=desc, disable=_QUIET or not show, leave=False)


def extract_task(workspace, spec, cfg, progress: bool | None = None) -> dict[str, Any]:
    """Extract one task (resumable): ``DIR/extraction/<task>/`` from its recordings.

    Parameters
    ----------
    workspace : Workspace or path
    spec : TaskSpec, or a built-in task name / spec path
    cfg : Config or ExtractConfig
    progress : bool, optional
        A progress bar (default: when stderr is a terminal; never in a worker process).

    Returns
    -------
    dict
        ``{"task", "folder", "trajectories", "cutouts", "accuracy" (dict or None),
        "skipped" (bool), "demos", "success_captures", "frames_per_s"}``.

    Raises
    ------
    InputError
        No recordings for the task, a missing calibration or a missing model-view mask.
    """
    from taskverify.extraction.accuracy import task_accuracy
    from taskverify.extraction.cutouts import CutoutCollector, relative_posix
    from taskverify.extraction.demos import extract_demo
    from taskverify.extraction.success import extract_success

    ws = workspace if isinstance(workspace, Workspace) else Workspace(workspace)
    spec = spec if isinstance(spec, TaskSpec) else load_task(spec)
    ecfg = cfg.extract if isinstance(cfg, Config) else cfg
    if not isinstance(ecfg, ExtractConfig):
        raise TypeError(f"cfg must be a Config or ExtractConfig, got {type(cfg).__name__}")
    task = spec.name
    folder = ws.extraction(task)
    h = config_hash(ecfg)
    traj_path = folder / "trajectories.json"
    acc_path = folder / "accuracy.json"
    summary = {
        "task": task,
        "folder": str(folder),
        "trajectories": str(traj_path),
        "cutouts": str(folder / "cutouts.json"),
    }
    if ws.is_done("extraction", h, key=task) and traj_path.is_file():
        from taskverify.dataset import read_json

        acc = read_json(acc_path).get(task) if acc_path.is_file() else None
        return {**summary, "accuracy": acc, "skipped": True}

    demos = find_episodes(ws.episodes_dir(task, "demo"))
    if not demos:
        raise InputError(
            ws.episodes_dir(task, "demo"),
            f"no demonstration episodes for task {task!r} (run `taskverify record` first)",
        )
    cameras = read_cameras(ws.cameras_json(task))
    successes = find_episodes(ws.episodes_dir(task, "success"))
    cutouts = CutoutCollector(folder, ws.root)
    total = sum(len(e) * len(e.cameras) for e in demos + successes)
    demo_entries, timings = [], []
    with _progress(total, f"extract {task}", progress) as bar:
        for ep in demos:
            d, tm = extract_demo(ep, cameras, spec, ecfg, cutouts, bar)
            d["episode"] = relative_posix(ep.root, ws.root)
            demo_entries.append((ep, d))
            timings.append(tm)
        by_instance: dict[str, list[Episode]] = defaultdict(list)
        for ep in successes:
            by_instance[ep.instance].append(ep)
        success_entries = []
        for inst in sorted(by_instance):
            for s in extract_success(by_instance[inst], cameras, spec, ecfg, cutouts, bar):
                ep = s.pop("_ep")
                s["episode"] = relative_posix(ep.root, ws.root)
                success_entries.append((ep, s))
    frames = sum(t["camera_frames"] for t in timings)
    secs = sum(t["seconds"] for t in timings)
    fps = frames / secs if secs > 0 else 0.0
    doc = {
        "task": task,
        "symmetry_order": spec.symmetry_order,
        "cameras": sorted({c for ep in demos for c in ep.cameras if c in cameras}),
        "demos": [d for _, d in demo_entries],
        "success": [s for _, s in success_entries],
    }
    write_json(folder / "cutouts.json", cutouts.entries)
    write_json(traj_path, doc)
    acc = task_accuracy(demo_entries, success_entries, cameras, spec, fps)
    if acc is not None:
        write_json(acc_path, {task: acc})
    ws.mark_done("extraction", h, key=task, config=dataclasses.asdict(ecfg))
    return {
        **summary,
        "accuracy": acc,
        "skipped": False,
        "demos": len(demo_entries),
        "success_captures": len(success_entries),
        "frames_per_s": fps,
    }


def _init_worker() -> None:
    global _QUIET
    _QUIET = True
    import cv2

    cv2.setNumThreads(1)  # one process per core: no second OpenCV pool on top


def _extract_one(root: str, spec: TaskSpec, cfg) -> dict[str, Any]:
    return extract_task(Workspace(root), spec, cfg)


def extract_tasks(
    workspace, specs, cfg, workers: int = 2, progress: bool | None = None
) -> list[dict[str, Any]]:
    """:func:`extract_task` for each of ``specs``, the tasks in up to ``workers`` processes.

    Tasks are independent (own folder, own seeded generators per episode), so the results
    are those of running them one after another.

    Parameters
    ----------
    workspace : Workspace or path
    specs : sequence of TaskSpec, built-in task names or spec paths
    cfg : Config or ExtractConfig
    workers : int
        Processes; 1 (or a single task) runs in this process.
    progress : bool, optional
        A progress bar where the tasks run in this process (default: when stderr is a
        terminal); worker processes show none.

    Returns
    -------
    list of dict
        :func:`extract_task`'s result per task, in the order of ``specs``.

    Raises
    ------
    InputError
        As :func:`extract_task` raised it for any task.
    """
    ws = workspace if isinstance(workspace, Workspace) else Workspace(workspace)
    specs = [s if isinstance(s, TaskSpec) else load_task(s) for s in specs]
    if workers <= 1 or len(specs) <= 1:
        return [extract_task(ws, s, cfg, progress) for s in specs]
    return in_processes(_extract_one, [(str(ws.root), s, cfg) for s in specs], workers)


def in_processes(fn, args: list[tuple], workers: int, initializer=_init_worker) -> list:
    """``[fn(*a) for a in args]``, in up to ``workers`` worker processes; an exception of
    any call is raised here.

    Forkserver, not fork: a child forked from a process whose OpenCV thread pool has run
    can deadlock (as for synthesis). The pool is closed and joined, so the workers exit on
    their own: the ``terminate()`` of leaving a pool's ``with`` block kills them before
    their finalizers run, and the semaphore tqdm makes in every process that uses it was
    then reported leaked at shutdown (resource_tracker's warning).
    """
    import multiprocessing as mp

    ctx = mp.get_context("forkserver" if os.name == "posix" else "spawn")
    with ctx.Pool(min(workers, len(args)), initializer=initializer) as pool:
        jobs = [pool.apply_async(fn, a) for a in args]
        results = [j.get() for j in jobs]
        pool.close()
        pool.join()
    return results
