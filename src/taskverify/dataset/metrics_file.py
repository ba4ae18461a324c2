"""``DIR/evaluation/metrics.json``, read and merged (its contents: docs/design.md §3.2).

Several stages write their part of it (``evaluate`` the tables, ``guide`` the trials,
``demo`` the timings), each merging its sections into what is there, so the reading and
merging live beside the workspace format rather than in any one of those stages.
"""

from __future__ import annotations

from pathlib import Path

from taskverify.dataset.io import read_json, write_json
from taskverify.errors import InputError


def read_metrics(path: Path) -> dict:
    """metrics.json as a dict ({} when missing); InputError if it is not one (the file is
    then left as it is: nothing is merged into it)."""
    doc = read_json(path) if path.is_file() else {}
    if not isinstance(doc, dict):
        raise InputError(path, "not a metrics file (expected an object): left as it is")
    return doc


def update_metrics(path: Path, **sections) -> dict:
    """Merge ``sections`` into metrics.json (task-level dicts are merged, not replaced),
    written atomically; returns the merged document."""
    doc = read_metrics(path)
    for key, value in sections.items():
        if isinstance(value, dict) and isinstance(doc.get(key), dict):
            doc[key] = {**doc[key], **value}
        else:
            doc[key] = value
    write_json(path, doc)
    return doc
