"""COCO-style annotation files with taskverify's extra per-object fields.

Standard COCO (``images``, ``annotations`` with ``bbox`` as ``[x, y, w, h]``,
``categories``), readable by pycocotools, plus per annotation:

* ``center``: ``[x, y]`` pixels, the object's true centre (not the box centre);
* ``theta``: in-plane angle, radians (docs/design.md §5);
* ``instance``: the task instance name; ``phase``: k in [0, 1] or null;
* ``task`` and ``role`` (``object``, ``target``, ``success``).

In memory taskverify uses ``xyxy`` boxes; :func:`coco_bbox` / :func:`xyxy` convert at this
boundary only.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from taskverify.dataset.io import read_json, write_json
from taskverify.errors import InputError
from taskverify.types import is_finite_number

ROLES = ("object", "target", "success")


def coco_bbox(box_xyxy) -> list[float]:
    """An ``xyxy`` box (pixels) as COCO's ``[x, y, w, h]``."""
    x0, y0, x1, y1 = (float(v) for v in box_xyxy)
    return [x0, y0, x1 - x0, y1 - y0]


def xyxy(bbox_xywh) -> list[float]:
    """A COCO ``[x, y, w, h]`` box (pixels) as ``xyxy``."""
    x, y, w, h = (float(v) for v in bbox_xywh)
    return [x, y, x + w, y + h]


def write_coco(
    path: str | os.PathLike,
    images: list[dict],
    annotations: list[dict],
    categories: list[dict],
    info: dict | None = None,
) -> None:
    """Write a COCO file atomically after validating it (raises ValueError on bad data)."""
    doc = {
        "info": info or {"description": "taskverify annotations"},
        "images": images,
        "annotations": annotations,
        "categories": categories,
    }
    validate_coco(doc, path)
    write_json(path, doc, indent=None)


def read_coco(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate a COCO annotation file; errors name the file and field."""
    doc = read_json(path)
    validate_coco(doc, path)
    return doc


def _int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _num(v: Any) -> bool:
    return is_finite_number(v)


def validate_coco(doc: Any, path: str | os.PathLike) -> None:
    """Check that ``doc`` (read from ``path``) is an annotation file of the format above;
    InputError naming the file and the first bad entry otherwise."""
    path = Path(path)
    if not isinstance(doc, dict):
        raise InputError(path, "expected a JSON object")
    for key in ("images", "annotations", "categories"):
        if not isinstance(doc.get(key), list):
            raise InputError(path, "missing or not a list", key)
    cat_ids = set()
    for i, c in enumerate(doc["categories"]):
        if (
            not isinstance(c, dict)
            or not isinstance(c.get("id"), int)
            or not isinstance(c.get("name"), str)
        ):
            raise InputError(path, 'expected {"id": int, "name": str}', f"categories[{i}]")
        if c["id"] in cat_ids:
            raise InputError(path, f"category id {c['id']} appears twice", f"categories[{i}].id")
        cat_ids.add(c["id"])
    img_ids = set()
    for i, im in enumerate(doc["images"]):
        where = f"images[{i}]"
        if not isinstance(im, dict):
            raise InputError(path, "expected an object", where)
        for key, ok in (
            ("id", isinstance(im.get("id"), int)),
            ("file_name", isinstance(im.get("file_name"), str)),
            ("width", isinstance(im.get("width"), int) and im.get("width", 0) > 0),
            ("height", isinstance(im.get("height"), int) and im.get("height", 0) > 0),
        ):
            if not ok:
                raise InputError(path, f"missing or invalid: {im.get(key)!r}", f"{where}.{key}")
        if im["id"] in img_ids:  # every annotation of that id would join both images
            raise InputError(path, f"image id {im['id']} appears twice", f"{where}.id")
        img_ids.add(im["id"])
    for i, a in enumerate(doc["annotations"]):
        where = f"annotations[{i}]"
        if not isinstance(a, dict):
            raise InputError(path, "expected an object", where)
        if not _int(a.get("image_id")) or a["image_id"] not in img_ids:
            raise InputError(
                path, f"refers to unknown image {a.get('image_id')!r}", f"{where}.image_id"
            )
        if not _int(a.get("category_id")) or a["category_id"] not in cat_ids:
            raise InputError(
                path, f"refers to unknown category {a.get('category_id')!r}", f"{where}.category_id"
            )
        bb = a.get("bbox")
        if not (
            isinstance(bb, list)
            and len(bb) == 4
            and all(_num(v) for v in bb)
            and bb[2] >= 0
            and bb[3] >= 0
        ):
            raise InputError(
                path, f"expected [x, y, w, h] with w, h >= 0, got {bb!r}", f"{where}.bbox"
            )
        if "center" in a and not (
            isinstance(a["center"], list)
            and len(a["center"]) == 2
            and all(_num(v) for v in a["center"])
        ):
            raise InputError(path, f"expected [x, y], got {a['center']!r}", f"{where}.center")
        if "theta" in a and a["theta"] is not None and not _num(a["theta"]):
            raise InputError(
                path, f"expected a finite number, got {a['theta']!r}", f"{where}.theta"
            )
        if a.get("phase") is not None and not (_num(a["phase"]) and 0 <= a["phase"] <= 1):
            raise InputError(
                path, f"expected a number in [0, 1] or null, got {a['phase']!r}", f"{where}.phase"
            )
        if "role" in a and a["role"] not in ROLES:
            raise InputError(path, f"expected one of {ROLES}, got {a['role']!r}", f"{where}.role")
