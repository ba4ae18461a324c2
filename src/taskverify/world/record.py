"""Simulated recording into a workspace: demonstrations, success captures, evaluation.

:func:`record_task` writes, for one task and one condition::

    DIR/recordings/<task>/cameras.json                      the nominal calibration
    DIR/recordings/<task>/demo/<instance>-<condition>-NN/     demonstrations (learned instances)
    DIR/recordings/<task>/success/<instance>-<condition>-NN/  success-outcome captures (learned)
    DIR/recordings/<task>/eval/<instance>-<condition>-NN/     evaluation episodes (all instances)
    DIR/recordings/done-<task>-<condition>.json             written last, with the config hash

in the episode format of :mod:`taskverify.dataset.episode` (frames of every camera, label
masks with :data:`~taskverify.world.truth.MASK_LABELS`, per-frame ground truth). Each
episode's manifest is written last and carries the config hash, so an interrupted run
resumes: finished episodes with the same hash are skipped, anything else is redone from
scratch. Episodes are the unit of work, spread over ``RecordConfig.workers`` processes
(one PyBullet client each, ``forkserver``/``spawn`` start method); every episode has its own
seed derived from the run's seed and the episode's identity, so the output does not depend
on the number of workers.
"""

from __future__ import annotations

import dataclasses
import hashlib
import multiprocessing as mp
import os
import shutil
import sys
import time
import zlib
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from taskverify.config import RecordConfig, config_hash
from taskverify.dataset.cameras import write_cameras
from taskverify.dataset.episode import EpisodeWriter
from taskverify.dataset.io import read_image, read_json
from taskverify.dataset.workspace import Workspace
from taskverify.errors import InputError
from taskverify.tasks.spec import TaskSpec
from taskverify.world.scene import CONDITIONS, check_condition, spec_cameras
from taskverify.world.truth import MASK_LABELS

RECORD_FORMAT = 2  # bump when the recorder's output changes for the same config
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
KINDS = ("demo", "success", "eval", "background")


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to record (picklable: sent to a worker process)."""

    spec: TaskSpec
    kind: str
    instance: str
    split: str
    index: int
    condition: str
    seed: int
    frames: int
    folder: str
    config_hash: str
    image_ext: str
    backgrounds: tuple[str, ...] = ()
    image_size: tuple[int, int] | None = None


@dataclass(frozen=True)
class RecordSummary:
    """What :func:`record_task` did."""

    task: str
    condition: str
    episodes: int
    recorded: int
    skipped: int
    frames: int
    seconds: float
    bytes: int

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


# ------------------------------------------------------------------------------ inputs
# Bytes per pixel of a recorded camera-frame on disk: its JPEG frame and PNG label mask
# (the built-in tasks' 400 x 320 frames take 30-40 kB), with room to spare.
BYTES_PER_PIXEL = 0.4


def estimated_bytes(jobs, cameras) -> int:
    """Disk space the ``jobs`` will take, from their frames and the cameras' sizes."""
    pixels = sum(c.width * c.height for c in cameras.values())
    return int(sum(j.frames for j in jobs) * pixels * BYTES_PER_PIXEL)


# The conditions whose scenes take their table cloth from ``--backgrounds``; the others
# keep the training scene's cloth, so backgrounds given for them would be ignored.
BACKGROUND_CONDITIONS = ("background", "novel")


def check_recordable(spec: TaskSpec, condition: str, backgrounds: tuple[str, ...]) -> None:
    """Refuse, before anything is written, a spec without the simulator's fields or whose
    parts cannot be built, and backgrounds given for a condition that does not use them."""
    from taskverify.world.shapes import check_buildable

    check_buildable(spec, "record")
    if backgrounds and condition not in BACKGROUND_CONDITIONS:
        raise InputError(
            "--backgrounds",
            f"only the {' and '.join(BACKGROUND_CONDITIONS)} conditions use table-cloth images; "
            f"the {condition} condition keeps the training cloth",
        )


def check_backgrounds(folder: str | os.PathLike) -> tuple[str, ...]:
    """The readable images in ``folder`` (sorted paths); InputError if none or one is bad."""
    path = Path(folder)
    if not path.exists():
        raise InputError(path, "backgrounds folder not found")
    if not path.is_dir():
        raise InputError(path, "backgrounds must be a folder of images")
    try:
        files = sorted(
            p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
        )
    except OSError as exc:
        raise InputError(path, f"cannot read the backgrounds folder: {exc}") from exc
    if not files:
        raise InputError(path, f"no images ({', '.join(IMAGE_SUFFIXES)}) in the backgrounds folder")
    for f in files:
        img = read_image(f)  # raises InputError naming the file
        if min(img.shape[:2]) < 16:
            raise InputError(
                f,
                f"background image is too small ({img.shape[1]} x "
                f"{img.shape[0]} pixels; need at least 16 x 16)",
            )
    return tuple(str(f.resolve()) for f in files)


def episode_seed(seed: int, task: str, kind: str, instance: str, index: int, condition: str) -> int:
    """Seed of one episode, from the run's seed and the episode's identity."""
    words = [
        seed,
        zlib.crc32(task.encode()),
        zlib.crc32(kind.encode()),
        zlib.crc32(instance.encode()),
        index,
        zlib.crc32(condition.encode()),
    ]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def record_hash(
    spec: TaskSpec, cfg: RecordConfig, condition: str, seed: int, backgrounds: tuple[str, ...]
) -> str:
    """Hash of everything that determines the recordings (not ``workers``)."""
    settings = dataclasses.asdict(cfg)
    settings.pop("workers", None)
    settings.pop("condition", None)
    try:
        spec_text = Path(spec.source).read_bytes() if spec.source else repr(spec).encode()
    except OSError:
        spec_text = repr(spec).encode()
    bg = [(b, os.path.getsize(b)) for b in backgrounds]
    return config_hash(
        settings, hashlib.sha256(spec_text).hexdigest(), condition, int(seed), bg, RECORD_FORMAT
    )


def plan_jobs(
    workspace: Workspace,
    spec: TaskSpec,
    cfg: RecordConfig,
    condition: str,
    seed: int,
    backgrounds: tuple[str, ...] = (),
) -> list[EpisodeJob]:
    """Every episode of one task and condition, in recording order (longest first)."""
    h = record_hash(spec, cfg, condition, seed, backgrounds)
    size = (cfg.width, cfg.height)
    size = None if all((c.width, c.height) == size for c in spec.cameras) else size
    counts = {
        "demo": (cfg.demos_per_instance, cfg.demo_frames, ("learned",)),
        "success": (1 if cfg.success_captures else 0, cfg.success_captures, ("learned",)),
        "eval": (cfg.eval_episodes_per_instance, cfg.eval_frames, ("learned", "novel")),
        "background": (cfg.background_episodes, cfg.background_frames, ("learned",)),
    }
    first_learned = next(i.name for i in spec.instances if i.split == "learned")
    jobs = []
    for kind in KINDS:
        n_eps, n_frames, splits = counts[kind]
        if n_frames <= 0:
            continue
        for inst in spec.instances:
            if inst.split not in splits:
                continue
            if kind == "background" and inst.name != first_learned:
                continue  # the empty scene is the same for every instance
            for i in range(n_eps):
                name = (
                    f"empty-{condition}-{i:02d}"
                    if kind == "background"
                    else f"{inst.name}-{condition}-{i:02d}"
                )
                folder = workspace.episodes_dir(spec.name, kind) / name
                jobs.append(
                    EpisodeJob(
                        spec=spec,
                        kind=kind,
                        instance=inst.name,
                        split=inst.split,
                        index=i,
                        condition=condition,
                        seed=episode_seed(seed, spec.name, kind, inst.name, i, condition),
                        frames=n_frames,
                        folder=str(folder),
                        config_hash=h,
                        image_ext=cfg.image_format,
                        backgrounds=backgrounds,
                        image_size=size,
                    )
                )
    jobs.sort(key=lambda j: -j.frames)
    return jobs


def is_finished(job: EpisodeJob) -> bool:
    """True when the episode's manifest exists with this job's config hash."""
    path = Path(job.folder) / "episode.json"
    if not path.is_file():
        return False
    try:
        meta = read_json(path)
    except InputError:
        return False
    return (
        isinstance(meta, dict)
        and meta.get("config_hash") == job.config_hash
        and len(meta.get("frames", [])) == job.frames
    )


# ------------------------------------------------------------------------------ episodes
_WORLDS: dict[tuple, Any] = {}


def _world_for(job: EpisodeJob):
    from taskverify.world.sim import PyBulletWorld

    key = (job.spec.name, job.spec.source, job.backgrounds, job.image_size)
    world = _WORLDS.get(key)
    if world is None:
        for w in _WORLDS.values():
            w.close()
        _WORLDS.clear()
        world = PyBulletWorld(
            job.spec, robot=False, backgrounds=job.backgrounds, image_size=job.image_size
        )
        _WORLDS[key] = world
    return world


def close_worlds() -> None:
    """Close the worlds this process keeps between episodes."""
    for w in _WORLDS.values():
        w.close()
    _WORLDS.clear()


def record_episode(job: EpisodeJob, world=None) -> tuple[int, int]:
    """Record one episode (redoing it from scratch); returns (frames, bytes written)."""
    from taskverify.world.episodes import background_plan, demo_plan, eval_plan, success_plan

    world = world if world is not None else _world_for(job)
    folder = Path(job.folder)
    if folder.exists():
        shutil.rmtree(folder)
    world.reset(job.instance, seed=job.seed, condition=job.condition)
    rng = np.random.default_rng(job.seed + 1)
    planner = {
        "demo": demo_plan,
        "success": success_plan,
        "eval": eval_plan,
        "background": background_plan,
    }[job.kind]
    plan = planner(world, rng, job.frames)
    extra = {
        "config_hash": job.config_hash,
        "holder": "hand",
        "record_format": RECORD_FORMAT,
        "segments": [st.segment for st in plan],
    }
    writer = EpisodeWriter(
        folder,
        task=job.spec.name,
        instance=job.instance,
        split=job.split,
        kind=job.kind,
        cameras=list(world.cameras),
        condition=job.condition,
        seed=job.seed,
        mask_labels=MASK_LABELS,
        image_ext=job.image_ext,
        extra=extra,
    )
    with writer:
        for st in plan:
            world.set_target_pose(st.target_pose)
            world.set_hand_visible(st.hand)
            world.set_object_pose(st.object_pose)
            obs = world.observe(phase=st.phase)
            writer.add_frame(st.time, obs.images, obs.masks, obs.truth)
    size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
    return len(plan), size


def _run_job(job: EpisodeJob) -> tuple[int, int]:
    return record_episode(job)


_RUNNER = None  # what workers run per job (None: record_episode); tests replace it


def _init_worker() -> None:
    from multiprocessing import util

    util.Finalize(None, close_worlds, exitpriority=10)


def _record_in_pool(jobs: list[EpisodeJob], n_workers: int, runner=None):
    """Yield (frames, bytes) per finished episode from a pool of worker processes.

    ``concurrent.futures`` rather than ``multiprocessing.Pool``: if a worker dies, the
    pool is reported broken (``BrokenProcessPool``) instead of waiting forever for the
    lost episode.
    """
    with ProcessPoolExecutor(n_workers, mp_context=_context(), initializer=_init_worker) as pool:
        futures = [pool.submit(runner or _run_job, job) for job in jobs]
        for fut in as_completed(futures):
            yield fut.result()


def _context():
    methods = mp.get_all_start_methods()
    return mp.get_context("forkserver" if "forkserver" in methods else "spawn")


# ------------------------------------------------------------------------------ task
def record_task(
    workspace: Workspace | str | os.PathLike,
    spec: TaskSpec | str,
    cfg: RecordConfig | None = None,
    *,
    condition: str | None = None,
    backgrounds: str | os.PathLike | tuple[str, ...] | None = None,
    seed: int = 0,
    workers: int | None = None,
    progress: bool | None = None,
    announce: Callable[[str], None] | None = None,
) -> RecordSummary:
    """Record every episode of one task under one condition into ``workspace``.

    Parameters
    ----------
    workspace : Workspace or path
        Created if missing.
    spec : TaskSpec or str
        The task (or a built-in name / spec path).
    cfg : RecordConfig, optional
        Frame counts and image settings (default: the quick profile's).
    condition : str, optional
        One of ``same``, ``background``, ``novel``, ``camera`` (default ``cfg.condition``).
        Demonstrations and success captures always use the learned instances, evaluation
        episodes every instance; the condition changes the scene.
    backgrounds : folder or tuple of image paths, optional
        Table-cloth images for the non-training conditions.
    seed : int
        Run seed; each episode's seed derives from it.
    workers : int, optional
        Processes (default ``cfg.workers``); 1 records in this process.
    progress : bool, optional
        Show a progress bar (default: when stderr is a terminal).
    announce : callable, optional
        Receives one line with the size of the work (episodes, frames, megabytes) before
        it starts.

    Raises
    ------
    InputError
        A bad spec (one without the simulator fields, or that differs from the spec the
        workspace keeps of that name), condition or backgrounds folder, or a recording
        larger than the free disk (:func:`estimated_bytes`), before anything is written.
    """
    ws = workspace if isinstance(workspace, Workspace) else Workspace(workspace)
    spec = spec if isinstance(spec, TaskSpec) else ws.task_spec(spec)
    cfg = cfg or RecordConfig()
    condition = check_condition(condition or cfg.condition)
    if isinstance(backgrounds, (str, os.PathLike)):
        backgrounds = check_backgrounds(backgrounds)
    backgrounds = tuple(backgrounds or ())
    check_recordable(spec, condition, backgrounds)
    ws.check_spec(spec)
    if not ws.manifest_path.exists():
        ws.create(seed=int(seed))
    ws.keep_spec(spec)  # the later stages read the task from the workspace
    t0 = time.perf_counter()
    jobs = plan_jobs(ws, spec, cfg, condition, seed, backgrounds)
    h = jobs[0].config_hash if jobs else record_hash(spec, cfg, condition, seed, backgrounds)
    key = f"{spec.name}-{condition}"
    total_frames = sum(j.frames for j in jobs)
    if ws.is_done("recordings", h, key) and all(is_finished(j) for j in jobs):
        return RecordSummary(spec.name, condition, len(jobs), 0, len(jobs), 0, 0.0, 0)
    todo = [j for j in jobs if not is_finished(j)]
    cams = spec_cameras(spec, (cfg.width, cfg.height))
    need = estimated_bytes(todo, cams)
    free = shutil.disk_usage(ws.root).free
    if need > free:
        raise InputError(
            ws.root,
            f"recording {len(todo)} episodes needs about {need / 1e6:.0f} MB; "
            f"{free / 1e6:.0f} MB are free",
        )
    if announce is not None and todo:
        announce(
            f"record {spec.name} ({condition}): {len(todo)} episodes, "
            f"{sum(j.frames for j in todo)} frames of {len(cams)} cameras, "
            f"about {need / 1e6:.0f} MB"
        )
    write_cameras(ws.cameras_json(spec.name), cams)
    n_workers = max(1, min(workers or cfg.workers, len(todo) or 1))
    show = sys.stderr.isatty() if progress is None else progress
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(
            total=sum(j.frames for j in todo),
            unit="frame",
            desc=f"record {spec.name} ({condition})",
            file=sys.stderr,
        )
    frames = nbytes = 0
    try:
        if n_workers == 1:
            for job in todo:
                f, b = record_episode(job)
                frames, nbytes = frames + f, nbytes + b
                if bar:
                    bar.update(f)
        else:
            for attempt in (1, 2):
                try:
                    for f, b in _record_in_pool(todo, n_workers, _RUNNER):
                        frames, nbytes = frames + f, nbytes + b
                        if bar:
                            bar.update(f)
                    break
                except BrokenProcessPool as exc:
                    # a worker died (killed, out of memory, a crash): its episode has no
                    # manifest; start fresh workers for what is left, once
                    todo = [j for j in todo if not is_finished(j)]
                    if attempt == 2:
                        raise RuntimeError(
                            f"record {spec.name}: a recording worker process died twice; "
                            f"{len(todo)} episodes unfinished (finished ones are kept: "
                            "re-run to resume)"
                        ) from exc
    finally:
        if bar:
            bar.close()
        if n_workers == 1:
            close_worlds()
    ws.mark_done(
        "recordings",
        h,
        key,
        task=spec.name,
        condition=condition,
        episodes=len(jobs),
        frames=total_frames,
    )
    return RecordSummary(
        spec.name,
        condition,
        len(jobs),
        len(todo),
        len(jobs) - len(todo),
        frames,
        time.perf_counter() - t0,
        nbytes,
    )


__all__ = [
    "CONDITIONS",
    "EpisodeJob",
    "RecordSummary",
    "check_backgrounds",
    "check_recordable",
    "plan_jobs",
    "record_episode",
    "record_task",
]
