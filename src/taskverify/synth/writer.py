"""Writing a synthetic dataset to disk (COCO + JPEGs) with both cores, and preview sheets.

Layout under ``Workspace(DIR).synth``::

    images/000000.jpg ...
    annotations.json     COCO (pycocotools-readable) with taskverify's extra fields; every
                         image entry has "split": "train" | "val"
    preview.png          with --preview N: N samples with their labels drawn
    done.json            config hash (the stage is skipped when it matches)
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np

from taskverify.config import SynthConfig
from taskverify.dataset import Workspace, write_coco, write_image
from taskverify.dataset.coco import coco_bbox
from taskverify.synth.backgrounds import load_background_folder
from taskverify.synth.generator import Sample, SynthGenerator
from taskverify.synth.sources import (
    load_scene_backgrounds,
    load_task_sources,
)
from taskverify.tasks import TaskSpec, category_names

VAL_EVERY = 20  # one image in 20 is held out for validation

_worker_gen: SynthGenerator | None = None
_worker_dir: Path | None = None
_worker_ext = ".jpg"


def build_generator(
    ws: Workspace,
    specs: Sequence[TaskSpec],
    cfg: SynthConfig,
    seed: int,
    backgrounds: str | os.PathLike | None = None,
) -> SynthGenerator:
    """A generator over the workspace's extraction outputs.

    Parameters
    ----------
    ws : Workspace
    specs : sequence of TaskSpec
        The tasks whose classes the images are labelled with.
    cfg : SynthConfig
    seed : int
        Image ``i`` is a function of ``(seed, i)``.
    backgrounds : path, optional
        A folder of the user's background images.

    Returns
    -------
    SynthGenerator
        Over the tasks' sources and their empty-scene captures as backgrounds.

    Raises
    ------
    InputError
        A task's extraction outputs or the background folder are missing or unusable.
    """
    user = load_background_folder(backgrounds) if backgrounds else []  # checked first
    sources = [load_task_sources(ws, spec) for spec in specs]
    scene = [img for spec in specs for img in load_scene_backgrounds(ws, spec)]
    return SynthGenerator(sources, category_names(specs), cfg, scene, user, seed)


CHUNK = 16  # images per task handed to a worker


def _init_worker(gen: SynthGenerator, out_dir: Path, ext: str) -> None:
    global _worker_gen, _worker_dir, _worker_ext
    _worker_gen, _worker_dir, _worker_ext = gen, out_dir, ext
    cv2.setNumThreads(1)


def _make(index: int) -> tuple[int, list[dict]]:
    assert _worker_gen is not None and _worker_dir is not None
    s = _worker_gen.sample(index)
    write_image(_worker_dir / f"{index:06d}{_worker_ext}", s.image, quality=92)
    return index, s.labels


def generate_dataset(
    gen: SynthGenerator,
    out_dir: str | os.PathLike,
    count: int,
    workers: int = 2,
    image_ext: str = ".jpg",
    progress: bool = False,
    extra: Iterable[tuple[str, Sample]] = (),
) -> dict:
    """Write ``count`` images and ``annotations.json`` (COCO) under ``out_dir``.

    Parameters
    ----------
    gen : SynthGenerator
    out_dir : path
        Images go to ``out_dir/images/``.
    count : int
        Composites: samples ``0 .. count - 1``, as ``images/<index:06d><image_ext>``.
    workers : int
        Processes (1: this one); the images do not depend on it.
    image_ext : str
        The composites' file suffix (``SynthConfig.image_format``), which picks the format.
    progress : bool
        Show a progress bar.
    extra : iterable of (name, Sample)
        Further images (the labelled demonstration frames, see :mod:`taskverify.synth.real`),
        written after the composites as ``images/<name>`` with ``"source":
        "demonstration"`` on their image entries.

    Returns
    -------
    dict
        ``images``, ``synthetic_images``, ``demonstration_images``, ``annotations``
        (counts), ``seconds``, ``images_per_s``, ``startup_s`` and
        ``steady_images_per_s`` (None when too few images to tell).
    """
    out_dir = Path(out_dir)
    img_dir = out_dir / "images"
    img_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    results: dict[int, list[dict]] = {}
    stamps: list[float] = []  # when each image arrived (for the steady-state rate)

    def collect(it) -> None:
        for index, labels in _progress(it, count, progress):
            results[index] = labels
            stamps.append(time.perf_counter())

    if workers > 1:
        # forkserver, not fork: a child forked from a process whose OpenCV thread pool has
        # run can deadlock.
        ctx = mp.get_context("forkserver" if os.name == "posix" else "spawn")
        with ctx.Pool(
            workers, initializer=_init_worker, initargs=(gen, img_dir, image_ext)
        ) as pool:
            collect(pool.imap_unordered(_make, range(count), chunksize=CHUNK))
    else:
        _init_worker(gen, img_dir, image_ext)
        collect(map(_make, range(count)))
    elapsed = time.perf_counter() - t0
    # Steady state: from the end of the first chunk per worker (the workers have started:
    # imported their libraries, received the generator) to the last image.
    warm = min(len(stamps) - 1, CHUNK * max(1, workers))
    steady = (
        (len(stamps) - 1 - warm) / (stamps[-1] - stamps[warm])
        if len(stamps) > warm + 1 and stamps[-1] > stamps[warm]
        else None
    )
    files = {i: (f"images/{i:06d}{image_ext}", "synthetic") for i in range(count)}
    for name, sample in extra:
        i = len(files)
        write_image(img_dir / name, sample.image, quality=92)
        files[i], results[i] = (f"images/{name}", "demonstration"), sample.labels
    images, anns = [], []
    for i in range(len(files)):
        images.append(
            {
                "id": i + 1,
                "file_name": files[i][0],
                "width": gen.width,
                "height": gen.height,
                "split": "val" if i % VAL_EVERY == VAL_EVERY - 1 else "train",
                "source": files[i][1],
            }
        )
        for lab in results[i]:
            x0, y0, x1, y1 = lab["box"]
            anns.append(
                {
                    "id": len(anns) + 1,
                    "image_id": i + 1,
                    "category_id": lab["category_id"],
                    "bbox": coco_bbox(lab["box"]),
                    "area": float((x1 - x0) * (y1 - y0)),
                    "iscrowd": 0,
                    **{
                        k: lab[k]
                        for k in (
                            "center",
                            "theta",
                            "instance",
                            "phase",
                            "task",
                            "role",
                            "visible_fraction",
                            "camera",
                        )
                    },
                }
            )
    cats = [
        {"id": i + 1, "name": n, "supercategory": n.split("/")[0]}
        for i, n in enumerate(gen.categories)
    ]
    write_coco(
        out_dir / "annotations.json",
        images,
        anns,
        cats,
        info={"description": "taskverify synthetic training images", "seed": gen.seed},
    )
    return {
        "images": len(images),
        "synthetic_images": count,
        "demonstration_images": len(images) - count,
        "annotations": len(anns),
        "seconds": elapsed,
        "images_per_s": count / max(elapsed, 1e-9),
        "startup_s": (stamps[0] - t0) if stamps else None,
        "steady_images_per_s": steady,
    }


def _progress(it, total: int, show: bool):
    if not show:
        return it
    from tqdm import tqdm

    return tqdm(it, total=total, desc="synth", unit="img")


def draw_labels(image: np.ndarray, labels: list[dict], categories: list[str]) -> np.ndarray:
    """A copy of ``image`` with boxes, centres, theta arrows and class names drawn."""
    out = image.copy()
    colors = {"object": (255, 60, 60), "target": (60, 160, 255), "success": (60, 220, 60)}
    for lab in labels:
        col = colors.get(lab["role"], (255, 255, 0))
        x0, y0, x1, y1 = (int(round(v)) for v in lab["box"])
        cv2.rectangle(out, (x0, y0), (x1, y1), col, 1)
        cx, cy = lab["center"]
        th = lab["theta"]
        L = 0.35 * max(x1 - x0, y1 - y0)
        cv2.arrowedLine(
            out,
            (int(cx), int(cy)),
            (int(cx + L * np.cos(th)), int(cy + L * np.sin(th))),
            col,
            1,
            tipLength=0.25,
        )
        cv2.circle(out, (int(round(cx)), int(round(cy))), 2, col, -1)
        name = categories[lab["category_id"] - 1].split("/")[1]
        cv2.putText(
            out, name, (x0, max(8, y0 - 2)), cv2.FONT_HERSHEY_SIMPLEX, 0.33, col, 1, cv2.LINE_AA
        )
    return out


def preview_sheet(gen: SynthGenerator, n: int, columns: int = 4, start: int = 0) -> np.ndarray:
    """A contact sheet of samples ``start .. start + n - 1`` with their labels drawn."""
    tiles = []
    for i in range(start, start + n):
        s: Sample = gen.sample(i)
        tiles.append(draw_labels(s.image, s.labels, gen.categories))
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[r : r + columns]) for r in range(0, len(tiles), columns)]
    return np.vstack(rows)
