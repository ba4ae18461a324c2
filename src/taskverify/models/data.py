"""Training samples and where they come from: a COCO file on disk or a generator.

A *sample source* is anything map-style (``len(src)``, ``src[i] -> Sample``) with a
``class_names`` attribute (detector classes ``"task/name"``, background excluded, so label
``k`` means ``class_names[k - 1]``). Two are provided:

* :class:`CocoSamples` reads a COCO file written by the synthesis stage and its images;
* :class:`GeneratedSamples` calls a function for each index, so that synthesis can run
  inside the data loader's workers (sample ``i`` must depend only on ``(seed, i)``).

Both are plain ``torch.utils.data.Dataset``-compatible objects.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from taskverify.dataset.coco import read_coco, xyxy
from taskverify.dataset.io import read_image, safe_relpath
from taskverify.errors import InputError


@dataclass
class Sample:
    """One annotated image.

    Attributes
    ----------
    image : array, shape (H, W, 3), uint8 RGB
    boxes : array, shape (N, 4), float32
        xyxy, pixels.
    labels : array, shape (N,), int64
        Detector class index, 1-based (0 is the background).
    centers : array, shape (N, 2), float32
        True object centres, pixels (NaN where unknown).
    thetas : array, shape (N,), float32
        In-plane angles, radians, wrapped to the class's symmetry period (NaN where unknown).
    """

    image: np.ndarray
    boxes: np.ndarray
    labels: np.ndarray
    centers: np.ndarray
    thetas: np.ndarray


@runtime_checkable
class SampleSource(Protocol):
    """What the training functions read samples from.

    A source may also have a ``fingerprint() -> str`` method naming its content; training
    resumes a checkpoint only for the same fingerprint (see :func:`fingerprint`).
    """

    class_names: Sequence[str]

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Sample: ...


def class_key(category: dict, annotation: dict) -> str:
    """The detector class name ``"task/name"`` of a COCO annotation.

    A category name that already contains ``/`` is used as is; otherwise it is prefixed by
    the annotation's ``task`` field, or else by the category's ``supercategory``.
    """
    name = category["name"]
    if "/" in name:
        return name
    task = annotation.get("task") or category.get("supercategory")
    return f"{task}/{name}" if task else name


class CocoSamples:
    """Samples from a COCO annotation file (see :mod:`taskverify.dataset.coco`) and images.

    Parameters
    ----------
    coco_path : path
        The annotation file.
    image_dir : path, optional
        Folder the images' ``file_name`` are relative to (default: the COCO file's folder).
    class_names : sequence of str, optional
        Detector classes ``"task/name"`` in label order. Default: the file's classes in
        order of category id. An annotation of another class raises :class:`InputError`.
    cache_mb : float
        Decoded images are kept in memory up to this many megabytes (training reads each
        image many times; decoding a 400 x 320 JPEG costs ~2 ms, a regressor step reads 32).
        0 disables the cache. Each data-loader worker process has its own. A cached image
        is the same array on every read: callers must not edit ``Sample.image`` in place.

    Raises
    ------
    InputError
        Missing or invalid file, unknown class, or an image path that leaves ``image_dir``.
    """

    def __init__(
        self,
        coco_path: str | os.PathLike,
        image_dir: str | os.PathLike | None = None,
        class_names: Sequence[str] | None = None,
        cache_mb: float = 2048.0,
    ):
        self.path = Path(coco_path)
        self._cache: dict[int, np.ndarray] = {}
        self._cache_left = int(cache_mb * 2**20)
        doc = read_coco(self.path)
        self._digest = hashlib.sha256(self.path.read_bytes()).hexdigest()[:16]
        self.image_dir = Path(image_dir) if image_dir is not None else self.path.parent
        cats = {c["id"]: c for c in doc["categories"]}
        per_image: dict[int, list[dict]] = {im["id"]: [] for im in doc["images"]}
        keys: dict[int, str] = {}  # annotation index -> class key
        for i, a in enumerate(doc["annotations"]):
            keys[i] = class_key(cats[a["category_id"]], a)
            per_image[a["image_id"]].append(a | {"_key": keys[i], "_index": i})
        if class_names is None:
            seen: list[str] = []
            for c in sorted(doc["categories"], key=lambda c: c["id"]):
                for i, a in enumerate(doc["annotations"]):
                    if a["category_id"] == c["id"] and keys[i] not in seen:
                        seen.append(keys[i])
            class_names = seen
        self.class_names = list(class_names)
        index = {name: k + 1 for k, name in enumerate(self.class_names)}
        self._images = []
        for im in doc["images"]:
            file = safe_relpath(self.image_dir, im["file_name"], self.path)
            anns = per_image[im["id"]]
            labels = []
            for a in anns:
                if a["_key"] not in index:
                    raise InputError(
                        self.path,
                        f"class {a['_key']!r} is not one of the detector's classes "
                        f"{self.class_names}",
                        f"annotations[{a['_index']}].category_id",
                    )
                labels.append(index[a["_key"]])
            self._images.append((file, (im["width"], im["height"]), anns, labels))

    def __len__(self) -> int:
        return len(self._images)

    def fingerprint(self) -> str:
        """The annotation file's content hash (images are taken to follow it) and where the
        images are relative to it, not their absolute folder: a workspace moved or copied
        elsewhere keeps its trained networks."""
        try:
            where = Path(os.path.relpath(self.image_dir.resolve(), self.path.parent.resolve()))
        except ValueError:  # another drive (Windows): no relative path
            where = self.image_dir.resolve()
        return f"coco:{self._digest}:{where.as_posix()}"

    def labels(self, index: int) -> np.ndarray:
        """Class labels of image ``index``, shape (N,), without reading the image."""
        return np.asarray(self._images[index][3], np.int64)

    def __getitem__(self, index: int) -> Sample:
        file, size, anns, labels = self._images[index]
        image = self._cache.get(index)
        if image is None:
            image = read_image(file, size=size)
            if image.nbytes <= self._cache_left:
                self._cache[index] = image
                self._cache_left -= image.nbytes
        nan2 = [float("nan")] * 2
        return Sample(
            image=image,
            boxes=np.asarray([xyxy(a["bbox"]) for a in anns], np.float32).reshape(-1, 4),
            labels=np.asarray(labels, np.int64),
            centers=np.asarray([a.get("center", nan2) for a in anns], np.float32).reshape(-1, 2),
            thetas=np.asarray(
                [float("nan") if a.get("theta") is None else a["theta"] for a in anns],
                np.float32,
            ),
        )


class GeneratedSamples:
    """Samples made on the fly: ``fn(rng, index) -> Sample`` with a per-index generator.

    Parameters
    ----------
    fn : callable
        Draws sample ``index`` from ``rng = numpy.random.default_rng([seed, index])``. Must
        be picklable to run in data-loader workers.
    length : int
        Number of samples.
    class_names : sequence of str
        Detector classes in label order.
    seed : int
    """

    def __init__(
        self,
        fn: Callable[[np.random.Generator, int], Sample],
        length: int,
        class_names: Sequence[str],
        seed: int = 0,
    ):
        self.fn, self.length, self.seed = fn, int(length), int(seed)
        self.class_names = list(class_names)

    def __len__(self) -> int:
        return self.length

    def fingerprint(self) -> str:
        fn = getattr(self.fn, "__qualname__", type(self.fn).__qualname__)
        return f"generated:{getattr(self.fn, '__module__', '')}.{fn}:{self.seed}:{self.length}"

    def __getitem__(self, index: int) -> Sample:
        if not 0 <= index < self.length:
            raise IndexError(index)
        return self.fn(np.random.default_rng([self.seed, int(index)]), int(index))


class Subset:
    """The samples ``indices`` of ``source`` (keeps ``class_names``)."""

    def __init__(self, source: SampleSource, indices: Sequence[int]):
        self.source, self.indices = source, [int(i) for i in indices]
        self.class_names = list(source.class_names)

    def __len__(self) -> int:
        return len(self.indices)

    def fingerprint(self) -> str:
        idx = hashlib.sha256(np.asarray(self.indices, np.int64).tobytes()).hexdigest()[:16]
        return f"subset:{fingerprint(self.source)}:{idx}"

    def __getitem__(self, index: int) -> Sample:
        return self.source[self.indices[index]]

    def labels(self, index: int) -> np.ndarray | None:
        fn = getattr(self.source, "labels", None)
        return None if fn is None else fn(self.indices[index])


def fingerprint(source: SampleSource) -> str:
    """What identifies a source's content: its ``fingerprint()``, else its type and size."""
    fn = getattr(source, "fingerprint", None)
    if callable(fn):
        return str(fn())
    return f"{type(source).__module__}.{type(source).__qualname__}:{len(source)}"


def split_train_val(
    source: SampleSource, val_fraction: float, seed: int
) -> tuple[SampleSource, SampleSource | None]:
    """Hold out a seeded random ``val_fraction`` of ``source`` (at least one sample if > 0)."""
    n = len(source)
    if val_fraction <= 0 or n < 2:
        return source, None
    n_val = min(n - 1, max(1, round(n * val_fraction)))
    perm = np.random.default_rng([seed, 7]).permutation(n)
    return Subset(source, np.sort(perm[n_val:])), Subset(source, np.sort(perm[:n_val]))


def open_samples(
    data: SampleSource | str | os.PathLike,
    class_names: Sequence[str] | None = None,
    image_dir: str | os.PathLike | None = None,
) -> SampleSource:
    """A sample source from a source or a COCO file path; checks the class list matches."""
    if isinstance(data, str | os.PathLike):
        return CocoSamples(data, image_dir, class_names)
    if not isinstance(data, SampleSource):
        raise InputError(None, f"expected a sample source or a COCO file, got {type(data)}")
    if class_names is not None and list(data.class_names) != list(class_names):
        raise InputError(
            None,
            f"the samples' classes {list(data.class_names)} differ from the model's "
            f"{list(class_names)}",
            "class_names",
        )
    return data
