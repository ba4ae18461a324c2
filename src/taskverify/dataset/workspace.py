"""The workspace: one folder holding every stage's outputs (docs/design.md §1).

::

    DIR/workspace.json                      version, profile, seed
    DIR/tasks/<task>.toml                   the task specs it was made with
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

A workspace keeps the spec of each task it holds (``DIR/tasks/``, written by the stage that
first records or imports the task), so that every later stage reads the same task without
being told again: :meth:`Workspace.task_specs` is how every stage picks its tasks.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from taskverify.dataset.io import read_json, write_json, write_text
from taskverify.errors import InputError
from taskverify.tasks.builtin import BUILTIN_TASKS, builtin_task_names, builtin_task_path
from taskverify.tasks.loading import load_task, parse_task
from taskverify.tasks.spec import NAME_PATTERN, TaskSpec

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

    @property
    def tasks_dir(self) -> Path:
        """``DIR/tasks``: the task specs the workspace was made with (:meth:`keep_spec`)."""
        return self.root / "tasks"

    def kept_spec_path(self, task: str) -> Path:
        return self.tasks_dir / f"{task}.toml"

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

    # ------------------------------------------------------------------ task specs
    def check_spec(self, spec: TaskSpec) -> bool:
        """True when the workspace keeps a copy of ``spec``, False when it keeps none of
        that name.

        Raises
        ------
        InputError
            Naming the spec's file, when the kept copy of the same name says otherwise
            (two versions of one task would mix in one workspace), or the kept copy's file
            when it is not a valid spec.
        """
        path = self.kept_spec_path(spec.name)
        if not path.is_file():
            return False
        if load_task(path) != spec:
            raise InputError(
                spec.source or spec.name,
                f"differs from the spec of {spec.name!r} that the workspace was made with "
                f"({path}): name the task to use that one, or give this one another name "
                "or another workspace",
            )
        return True

    def keep_spec(self, spec: TaskSpec) -> None:
        """Keep ``spec`` in the workspace as ``DIR/tasks/<name>.toml`` (its TOML text as
        given, written atomically), so that the later stages read the task it was recorded
        with; a copy already there is kept.

        Called where a stage first writes a task's recordings (``record``, ``import``),
        after the stage's own checks.

        Raises
        ------
        InputError
            ``spec`` differs from the copy kept of that name (:meth:`check_spec`).
        """
        if self.check_spec(spec):
            return
        if parse_task(tomllib.loads(spec.text), spec.source) != spec:  # a stale text
            raise ValueError(f"task {spec.name!r}: its text does not describe the spec")
        write_text(self.kept_spec_path(spec.name), spec.text)

    def task_names(self) -> list[str]:
        """The workspace's own tasks: those it keeps a spec of, and those with recorded
        demonstrations (a workspace made before specs were kept), the built-in tasks first
        in their usual order, then by name."""
        names = set()
        if self.tasks_dir.is_dir():
            names |= {p.stem for p in self.tasks_dir.glob("*.toml") if p.is_file()}
        if (self.root / "recordings").is_dir():
            names |= {p.name for p in (self.root / "recordings").iterdir() if (p / "demo").is_dir()}
        names = {n for n in names if NAME_PATTERN.fullmatch(n)}
        order = {n: i for i, n in enumerate(BUILTIN_TASKS)}
        return sorted(names, key=lambda n: (order.get(n, len(order)), n))

    def task_spec(self, name_or_path: str | os.PathLike) -> TaskSpec:
        """The spec a task name or file names, here: a name is the workspace's kept copy,
        else the built-in task, else a file; a file's spec must agree with the copy kept
        of its name.

        Raises
        ------
        InputError
            An unknown name, a bad spec, or a spec that differs from the kept copy.
        """
        s = os.fspath(name_or_path)
        if NAME_PATTERN.fullmatch(s) and not s.endswith(".toml"):
            if self.kept_spec_path(s).is_file():
                return load_task(self.kept_spec_path(s))
            if s in builtin_task_names():
                return load_task(builtin_task_path(s))
            if not Path(s).exists():
                own = self.task_names()
                raise InputError(
                    s,
                    "unknown task; "
                    + (f"the workspace's tasks are {own}, " if own else "")
                    + f"built-in tasks are {builtin_task_names()} (or give a path to a "
                    ".toml spec)",
                )
        spec = load_task(s)
        self.check_spec(spec)
        return spec

    def task_specs(self, names: Sequence[str | os.PathLike] | None = None) -> list[TaskSpec]:
        """The specs of the tasks a stage works on: those ``names`` names (each as
        :meth:`task_spec` resolves it), or without names the workspace's own
        (:meth:`task_names`: its kept specs, else for older workspaces the built-in task of
        each recorded name).

        Raises
        ------
        InputError
            No task at all, a recorded task that is neither kept nor built in, a task
            named twice, or what :meth:`task_spec` refuses.
        """
        if names:
            specs = [self.task_spec(n) for n in names]
        else:
            specs = [self._own_spec(n) for n in self.task_names()]
            if not specs:
                raise InputError(
                    self.root / "recordings",
                    "no recorded tasks (run `taskverify record` or `taskverify import` first, "
                    "or name the tasks with --task)",
                )
        seen: set[str] = set()
        for spec in specs:
            if spec.name in seen:
                raise InputError("--task", f"task {spec.name!r} is given twice")
            seen.add(spec.name)
        return specs

    def _own_spec(self, name: str) -> TaskSpec:
        if self.kept_spec_path(name).is_file():
            return load_task(self.kept_spec_path(name))
        if name in builtin_task_names():
            return load_task(builtin_task_path(name))
        raise InputError(
            self.recordings(name),
            f"task {name!r} is not built in and the workspace keeps no spec of it: pass its "
            "spec with --task FILE.toml",
        )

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
