"""The workspace: one folder holding every stage's outputs (docs/design.md §1).

::

    DIR/workspace.json                      version, profile, seed
    DIR/recordings/<task>/cameras.json      calibration of the recording cameras
    DIR/recordings/<task>/<kind>/<episode>/ demo | success | eval episodes (see episode.py)
    DIR/extraction/<task>/                  appearance models, trajectories, accuracy.json
    DIR/synth/                              images/ + annotations.json (COCO)
    DIR/models/                             detector and regressor checkpoints + config
    DIR/evaluation/metrics.json             docs/design.md §3.2
    DIR/guidance/<task>/<condition>.jsonl   robot trials
    DIR/report/index.html, report.md

Each stage records what it finished in ``DIR/<stage>/done.json`` with the hash of the config
that produced it; a stage whose ``done.json`` matches its current config is skipped.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from taskverify.dataset.io import read_json, write_json
from taskverify.errors import InputError

WORKSPACE_VERSION = 1
STAGES = ("recordings", "extraction", "synth", "models", "evaluation", "guidance", "report")


class Workspace:
    """Paths of a workspace folder and the done-markers of its stages."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)

    # ------------------------------------------------------------------ layout
    def stage_dir(self, stage: str) -> Path:
        """``DIR/<stage>``; ValueError for a stage not in ``STAGES``."""
        if stage not in STAGES:
            raise ValueError(f"unknown stage {stage!r}; stages are {STAGES}")
        return self.root / stage

    def recordings(self, task: str) -> Path:
        return self.root / "recordings" / task

    def cameras_json(self, task: str) -> Path:
        return self.recordings(task) / "cameras.json"

    def episodes_dir(self, task: str, kind: str) -> Path:
        return self.recordings(task) / kind

    def extraction(self, task: str) -> Path:
        return self.root / "extraction" / task

    @property
    def synth(self) -> Path:
        return self.root / "synth"

    @property
    def models(self) -> Path:
        return self.root / "models"

    @property
    def evaluation(self) -> Path:
        return self.root / "evaluation"

    @property
    def metrics_json(self) -> Path:
        return self.evaluation / "metrics.json"

    @property
    def report(self) -> Path:
        return self.root / "report"

    # ------------------------------------------------------------------ manifest
    @property
    def manifest_path(self) -> Path:
        return self.root / "workspace.json"

    def create(self, **info: Any) -> None:
        """Create the folder and ``workspace.json`` (kept if it exists and matches)."""
        self.root.mkdir(parents=True, exist_ok=True)
        if self.manifest_path.exists():
            self.check()
            return
        write_json(self.manifest_path, {"version": WORKSPACE_VERSION, **info})

    def check(self) -> dict[str, Any]:
        """Validate ``workspace.json``: exists, is JSON, and is this version."""
        if not self.root.is_dir():
            raise InputError(self.root, "workspace folder not found")
        if not self.manifest_path.exists():
            raise InputError(
                self.manifest_path,
                "missing: not a taskverify workspace (`taskverify record` or `demo` makes one)",
            )
        doc = read_json(self.manifest_path)
        if not isinstance(doc, dict) or doc.get("version") != WORKSPACE_VERSION:
            raise InputError(
                self.manifest_path,
                f"workspace version "
                f"{doc.get('version') if isinstance(doc, dict) else doc!r} is not "
                f"{WORKSPACE_VERSION} (made by another taskverify version)",
                "version",
            )
        return doc

    # ------------------------------------------------------------------ resumability
    def _done_path(self, stage: str, key: str) -> Path:
        return (
            self.stage_dir(stage) / f"done-{key}.json"
            if key
            else self.stage_dir(stage) / "done.json"
        )

    def is_done(self, stage: str, config_hash: str, key: str = "") -> bool:
        """True if ``stage`` (optionally one ``key`` of it, e.g. a task) finished with this
        config."""
        p = self._done_path(stage, key)
        if not p.is_file():
            return False
        try:
            return read_json(p).get("config_hash") == config_hash
        except (InputError, AttributeError):
            return False

    def mark_done(self, stage: str, config_hash: str, key: str = "", **info: Any) -> None:
        """Record that ``stage`` (or one ``key`` of it) finished with this config; ``info``
        (JSON values) is kept beside the hash."""
        write_json(self._done_path(stage, key), {"config_hash": config_hash, **info})
