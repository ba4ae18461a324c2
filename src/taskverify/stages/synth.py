"""The ``synth`` stage: ``DIR/synth/`` (COCO + JPEGs, the layout is in
:mod:`taskverify.synth.writer`) composited around the workspace's extraction outputs."""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Sequence
from pathlib import Path

from taskverify.config import Config, config_hash
from taskverify.dataset import Workspace
from taskverify.stages.base import UP_TO_DATE, StageSummary
from taskverify.tasks import TaskSpec


def run(
    workspace: Workspace,
    specs: Sequence[TaskSpec],
    config: Config,
    progress: bool,
    *,
    count: int | None = None,
    backgrounds: str | os.PathLike | None = None,
    preview: int = 0,
    workers: int = 2,
) -> StageSummary:
    """Composite the synthetic training images of ``specs`` (resumable).

    Skipped when done with the same ``config.synth``, count, seed, tasks, backgrounds and
    extraction outputs; otherwise the old dataset's marker and labels are removed first,
    so an interrupted run never leaves old labels over new images.

    Parameters
    ----------
    workspace, specs, config, progress
        As every stage (:class:`taskverify.stages.base.Stage`).
    count : int, optional
        Composites to write (default ``config.synth.count``; ``taskverify synth --count``).
    backgrounds : path, optional
        A folder of the user's background images (``--backgrounds``).
    preview : int
        Samples drawn into ``DIR/synth/preview.png``, also when up to date (0: none;
        ``--preview``).
    workers : int
        Processes that render the images (``--workers``).

    Returns
    -------
    StageSummary
        ``details``: ``{"skipped": True}``, or
        :func:`~taskverify.synth.writer.generate_dataset`'s statistics.

    Raises
    ------
    InputError
        As :func:`~taskverify.synth.writer.build_generator`.
    """
    t0 = time.perf_counter()  # imports included
    from taskverify.dataset import write_image
    from taskverify.synth import writer
    from taskverify.synth.sources import check_demonstration_episodes

    ws, cfg = workspace, config.synth
    count = cfg.count if count is None else count
    bg_key = None if backgrounds is None else str(Path(backgrounds).resolve())
    key = config_hash(
        cfg,
        count,
        config.seed,
        [s.name for s in specs],
        bg_key,
        [_extraction_stamp(ws, s) for s in specs],
    )
    if cfg.demonstration_frames:  # read after the old labels go: checked before
        for spec in specs:
            check_demonstration_episodes(ws, spec)
    gen = writer.build_generator(ws, specs, cfg, config.seed, backgrounds)
    if preview:
        write_image(ws.synth / "preview.png", writer.preview_sheet(gen, preview))
    if ws.is_done("synth", key):
        return StageSummary.since(
            t0, "synth", specs, [ws.synth], UP_TO_DATE, True, {"skipped": True}
        )
    # An older dataset is about to be overwritten image by image: its marker and labels go
    # first, so an interrupted run never leaves old labels over new images (a re-run redoes
    # the whole dataset, and train refuses to start without annotations.json).
    (ws.synth / "done.json").unlink(missing_ok=True)
    (ws.synth / "annotations.json").unlink(missing_ok=True)
    extra = _demonstration_frames(ws, specs, gen) if cfg.demonstration_frames else ()
    stats = writer.generate_dataset(
        gen, ws.synth, count, workers, cfg.image_format, progress, extra
    )
    ws.mark_done("synth", key, **stats)
    text = (
        f"{stats['images']} images, {stats['annotations']} labels "
        f"({stats['images_per_s']:.0f} images/s)"
    )
    return StageSummary.since(t0, "synth", specs, [ws.synth], text, details=stats)


def _demonstration_frames(ws: Workspace, specs, gen):
    """``(file name, Sample)`` of every labelled demonstration frame of ``specs``."""
    from taskverify.synth.real import real_samples

    by_task = {s.spec.name: s for s in gen.sources}
    k = 0
    for spec in specs:
        for _, _, _, sample in real_samples(ws, spec, by_task[spec.name], gen.categories):
            yield f"demo_{k:06d}.jpg", sample
            k += 1


def _extraction_stamp(ws: Workspace, spec: TaskSpec) -> str:
    """Content hash of the extraction outputs synthesis reads, so new ones redo synthesis."""
    h = hashlib.sha256()
    for name in ("trajectories.json", "cutouts.json"):
        p = ws.extraction(spec.name) / name
        h.update(p.read_bytes() if p.exists() else b"")
    return h.hexdigest()[:16]
