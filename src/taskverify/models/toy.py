"""A procedural toy data set for testing and benchmarking the detector and the regressor.

The real training images come from the synthesis stage; until then, and in the tests, this
module draws stand-ins with the same annotation content: textured bars, blocks, rings and
assemblies of them ("pegs", "holes", "pliers", ...) pasted on noisy textured backgrounds,
each with its box, its *true* centre (not the box centre: the plier's centre is its jaw
tips, as in the task specs' part frames) and its in-plane angle ``theta`` wrapped to the
class's symmetry period. The class names are those of the three built-in task specs
(8 classes), each shape drawn so that its look really has the symmetry order its task
declares, so theta is learnable.

Everything is a function of ``(seed, index)``: :class:`ToySamples` renders image ``i`` the
same way on every call, in any process, which is what a data loader with workers needs.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from taskverify.dataset.coco import coco_bbox, write_coco
from taskverify.dataset.io import write_image
from taskverify.geometry.angles import wrap_to_symmetry
from taskverify.models.data import Sample

# Polygons in the object frame: u along the principal axis (theta), v across it, in units of
# the object's length L. Each part: (polygon (K, 2), colour index 0 = main, 1 = dark, 2 = cap).
_Part = tuple[np.ndarray, int]


def _rect(u0: float, v0: float, u1: float, v1: float) -> np.ndarray:
    return np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]], dtype=np.float64)


def _peg() -> tuple[list[_Part], tuple[float, float]]:
    return [(_rect(-0.5, -0.12, 0.5, 0.12), 0)], (0.0, 0.0)


def _hole() -> tuple[list[_Part], tuple[float, float]]:
    return [(_rect(-0.5, -0.32, 0.5, 0.32), 0), (_rect(-0.22, -0.08, 0.22, 0.08), 1)], (0.0, 0.0)


def _peg_in_hole() -> tuple[list[_Part], tuple[float, float]]:
    parts, _ = _hole()
    return [*parts, (_rect(-0.2, -0.06, 0.2, 0.06), 2)], (0.0, 0.0)


def _toolbox_part() -> tuple[list[_Part], tuple[float, float]]:  # a rectangular ring (tray rim)
    return [(_rect(-0.5, -0.3, 0.5, 0.3), 0), (_rect(-0.4, -0.2, 0.4, 0.2), 1)], (0.0, 0.0)


def _toolbox_closed() -> tuple[list[_Part], tuple[float, float]]:
    return [
        (_rect(-0.5, -0.34, 0.5, 0.34), 0),
        (_rect(-0.5, -0.03, 0.5, 0.03), 1),  # the seam between the halves
        (_rect(-0.08, -0.34, 0.08, -0.22), 2),  # the handle
        (_rect(-0.08, 0.22, 0.08, 0.34), 2),
    ], (0.0, 0.0)


def _plier() -> tuple[list[_Part], tuple[float, float]]:
    handle = _rect(-0.5, -0.07, 0.05, 0.07)
    jaw_a = np.array([[0.0, -0.02], [0.5, -0.16], [0.5, -0.08], [0.05, 0.04]])
    jaw_b = jaw_a * np.array([1.0, -1.0])
    # The centre is midway between the jaw tips (the plier's part frame in the task spec).
    return [(handle, 0), (jaw_a, 1), (jaw_b, 1)], (0.5, 0.0)


def _strip() -> tuple[list[_Part], tuple[float, float]]:
    return [(_rect(-0.5, -0.06, 0.5, 0.06), 0), (_rect(0.36, -0.06, 0.5, 0.06), 2)], (0.0, 0.0)


def _plier_on_strip() -> tuple[list[_Part], tuple[float, float]]:
    strip, _ = _strip()
    plier, _ = _plier()
    # The plier lies across the strip, jaw tips on it, scaled to 0.6 of the strip's length.
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    moved = [((p - [0.5, 0.0]) * 0.6 @ rot.T, c) for p, c in plier]
    return [*strip, *moved], (0.0, 0.0)


@dataclass(frozen=True)
class ToyClass:
    """One toy class: detector class name ``task/name``, symmetry order, shape, colour."""

    name: str
    symmetry_order: int
    shape: Callable[[], tuple[list[_Part], tuple[float, float]]]
    hue: tuple[int, int, int]  # base RGB colour
    role: str


TOY_CLASSES: tuple[ToyClass, ...] = (
    ToyClass("insertion/peg", 2, _peg, (200, 40, 30), "object"),
    ToyClass("insertion/hole", 2, _hole, (140, 150, 170), "target"),
    ToyClass("insertion/peg_in_hole", 2, _peg_in_hole, (150, 120, 160), "success"),
    ToyClass("toolbox/toolbox_part", 2, _toolbox_part, (40, 80, 200), "object"),
    ToyClass("toolbox/toolbox_closed", 2, _toolbox_closed, (30, 60, 150), "success"),
    ToyClass("plier_strip/plier", 1, _plier, (230, 200, 30), "object"),
    ToyClass("plier_strip/strip", 1, _strip, (60, 170, 80), "target"),
    ToyClass("plier_strip/plier_on_strip", 1, _plier_on_strip, (140, 190, 60), "success"),
)
TOY_CLASS_NAMES = [c.name for c in TOY_CLASSES]
TOY_SYMMETRY_ORDERS = {c.name: c.symmetry_order for c in TOY_CLASSES}

# Which classes appear together: per task, (object, target) in progress or success alone.
_TASKS = {
    "insertion": ((0, 1), (2,)),
    "toolbox": ((3, 3), (4,)),
    "plier_strip": ((5, 6), (7,)),
}


def _background(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A table-cloth-like background: smooth colour blotches, a weave, grain and clutter."""
    import cv2

    coarse = rng.uniform(40, 215, size=(4, 5, 3)).astype(np.float32)
    img = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    period = rng.uniform(4.0, 14.0)
    angle = rng.uniform(0, np.pi)
    weave = np.sin((xx * np.cos(angle) + yy * np.sin(angle)) * 2 * np.pi / period)
    img += rng.uniform(0, 18) * weave[..., None]
    img += rng.normal(0, rng.uniform(3, 12), size=img.shape).astype(np.float32)
    for _ in range(rng.integers(1, 5)):  # unlabelled clutter: ellipses and lines
        colour = tuple(float(c) for c in rng.uniform(0, 255, 3))
        centre = (int(rng.uniform(0, width)), int(rng.uniform(0, height)))
        if rng.random() < 0.5:
            axes = (int(rng.uniform(3, width / 8)), int(rng.uniform(3, height / 8)))
            cv2.ellipse(img, centre, axes, float(rng.uniform(0, 180)), 0, 360, colour, -1)
        else:
            end = (int(rng.uniform(0, width)), int(rng.uniform(0, height)))
            cv2.line(img, centre, end, colour, int(rng.integers(1, 4)))
    return img


def _paint(
    img: np.ndarray,
    rng: np.random.Generator,
    cls: ToyClass,
    centre_xy: np.ndarray,
    length: float,
    theta: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``cls`` into ``img`` (float32, in place); return its box (4,) and centre (2,)."""
    import cv2

    parts, origin = cls.shape()
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    # The object's frame origin (its labelled centre) goes to centre_xy.
    to_image = lambda p: (np.asarray(p) - origin) * length @ rot.T + centre_xy  # noqa: E731
    base = np.array(cls.hue, np.float32) + rng.uniform(-25, 25, 3).astype(np.float32)
    colours = [base, base * 0.35, np.clip(base[::-1] * 0.8 + 60, 0, 255)]
    h, w = img.shape[:2]
    texture = rng.integers(0, 3)  # plain, stripes along the axis, speckle
    period = max(3.0, length * rng.uniform(0.08, 0.2))
    all_pts = []
    for poly, ci in parts:
        pts = to_image(poly)
        all_pts.append(pts)
        mask = np.zeros((h, w), np.uint8)
        cv2.fillPoly(mask, [np.round(pts * 16).astype(np.int32)], 255, cv2.LINE_AA, shift=4)
        ys, xs = np.nonzero(mask)
        if len(xs) == 0:
            continue
        colour = np.broadcast_to(colours[ci], (len(xs), 3)).copy()
        if texture == 1:
            along = (xs - centre_xy[0]) * np.cos(theta) + (ys - centre_xy[1]) * np.sin(theta)
            colour *= (0.85 + 0.15 * np.sign(np.sin(2 * np.pi * along / period)))[:, None]
        elif texture == 2:
            colour *= rng.uniform(0.75, 1.15, size=(len(xs), 1))
        shade = 0.9 + 0.2 * rng.random()
        alpha = (mask[ys, xs].astype(np.float32) / 255.0)[:, None]
        img[ys, xs] = alpha * colour * shade + (1 - alpha) * img[ys, xs]
    pts = np.concatenate(all_pts)
    box = np.array([pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()])
    return box, np.asarray(centre_xy, np.float64)


class ToySamples:
    """Map-style source of toy samples: ``ToySamples(n, seed)[i]`` is a :class:`Sample`.

    Parameters
    ----------
    n : int
        Number of samples.
    seed : int
        Sample ``i`` is drawn from ``numpy.random.default_rng([seed, i])``.
    width, height : int
        Image size, pixels (the paper's 400 x 320 by default; tests use e.g. 80 x 64).
    length_range : (float, float), optional
        Object length range, pixels; default scales 22-150 px with the image's height
        (boxes then span about 15-200 px at 400 x 320).
    """

    class_names = TOY_CLASS_NAMES
    symmetry_orders = TOY_SYMMETRY_ORDERS

    def __init__(
        self,
        n: int,
        seed: int = 0,
        width: int = 400,
        height: int = 320,
        length_range: tuple[float, float] | None = None,
    ):
        self.n = int(n)
        self.seed = int(seed)
        self.width, self.height = int(width), int(height)
        s = height / 320.0
        self.length_range = length_range or (22.0 * s, 150.0 * s)

    def __len__(self) -> int:
        return self.n

    def fingerprint(self) -> str:
        return f"toy:{self.n}:{self.seed}:{self.width}x{self.height}:{self.length_range}"

    def __getitem__(self, index: int) -> Sample:
        if not 0 <= index < self.n:
            raise IndexError(index)
        return self.render(np.random.default_rng([self.seed, int(index)]))[0]

    def render(self, rng: np.random.Generator) -> tuple[Sample, list[str]]:
        """Draw one scene; returns the sample and the task of each object."""
        img = _background(rng, self.width, self.height)
        task = list(_TASKS)[rng.integers(len(_TASKS))]
        in_progress, success = _TASKS[task]
        members = in_progress if rng.random() < 0.65 else success
        if rng.random() < 0.1:
            members = members[:1]
        boxes, labels, centres, thetas, tasks = [], [], [], [], []
        lo, hi = self.length_range
        for ci in members:
            cls = TOY_CLASSES[ci]
            for _attempt in range(20):
                length = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
                theta = float(rng.uniform(-np.pi, np.pi))
                margin = 0.55 * length
                x_lo, x_hi = margin, self.width - margin
                y_lo, y_hi = margin, self.height - margin
                if x_lo >= x_hi or y_lo >= y_hi:
                    continue
                c = np.array([rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)])
                box = _box_of(cls, c, length, theta)
                if _inside(box, self.width, self.height) and all(_iou(box, b) < 0.2 for b in boxes):
                    break
            else:
                continue
            box, centre = _paint(img, rng, cls, c, length, theta)
            boxes.append(box)
            labels.append(ci + 1)
            centres.append(centre)
            thetas.append(wrap_to_symmetry(theta, cls.symmetry_order))
            tasks.append(cls.name.split("/")[0])
        image = np.clip(img, 0, 255).astype(np.uint8)
        sample = Sample(
            image=image,
            boxes=np.asarray(boxes, np.float32).reshape(-1, 4),
            labels=np.asarray(labels, np.int64),
            centers=np.asarray(centres, np.float32).reshape(-1, 2),
            thetas=np.asarray(thetas, np.float32),
        )
        return sample, tasks


def _box_of(cls: ToyClass, centre: np.ndarray, length: float, theta: float) -> np.ndarray:
    parts, origin = cls.shape()
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    pts = np.concatenate([(p - origin) * length @ rot.T + centre for p, _ in parts])
    return np.array([pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()])


def _inside(box: np.ndarray, width: int, height: int) -> bool:
    return bool(box[0] >= 0 and box[1] >= 0 and box[2] <= width - 1 and box[3] <= height - 1)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def write_toy_coco(
    folder: str | os.PathLike,
    n: int,
    seed: int = 0,
    width: int = 400,
    height: int = 320,
    image_format: str = ".jpg",
    length_range: tuple[float, float] | None = None,
) -> Path:
    """Render ``n`` toy images into ``folder/images`` and their COCO file ``folder/coco.json``.

    ``length_range`` is as for :class:`ToySamples`. Categories are written as COCO expects
    them: ``name`` the class name within its task and ``supercategory`` the task; each
    annotation also carries ``task``, ``role``, ``center``, ``theta``, ``instance`` and
    ``phase`` (see :mod:`taskverify.dataset.coco`).

    Returns
    -------
    Path
        The COCO file.
    """
    folder = Path(folder)
    src = ToySamples(n, seed, width, height, length_range)
    categories = [
        {"id": i + 1, "name": c.name.split("/")[1], "supercategory": c.name.split("/")[0]}
        for i, c in enumerate(TOY_CLASSES)
    ]
    images, annotations = [], []
    for i in range(n):
        sample, tasks = src.render(np.random.default_rng([seed, i]))
        file_name = f"images/{i:06d}{image_format}"
        write_image(folder / file_name, sample.image)
        images.append({"id": i + 1, "file_name": file_name, "width": width, "height": height})
        for box, label, centre, theta, task in zip(
            sample.boxes, sample.labels, sample.centers, sample.thetas, tasks, strict=True
        ):
            bbox = coco_bbox(box)
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": i + 1,
                    "category_id": int(label),
                    "bbox": bbox,
                    "area": bbox[2] * bbox[3],
                    "iscrowd": 0,
                    "center": [float(centre[0]), float(centre[1])],
                    "theta": float(theta),
                    "task": task,
                    "role": TOY_CLASSES[int(label) - 1].role,
                    "instance": "toy",
                    "phase": None,
                }
            )
    path = folder / "coco.json"
    write_coco(path, images, annotations, categories, info={"description": "taskverify toy set"})
    return path
