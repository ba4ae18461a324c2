"""The task specs shipped with the package (TOML files beside this module) and how a
task name or a path names a spec file."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from taskverify.errors import InputError

BUILTIN_TASKS = ("insertion", "toolbox", "plier_strip")


def builtin_task_names() -> list[str]:
    """Names of the specs shipped with the package, sorted."""
    files = resources.files("taskverify.tasks")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


def builtin_task_path(name: str) -> Path:
    """The file of the built-in task ``name`` (one of :func:`builtin_task_names`)."""
    return Path(str(resources.files("taskverify.tasks") / f"{name}.toml"))


def resolve_task_path(name_or_path: str | os.PathLike) -> Path:
    """A built-in task name or a path to a ``.toml`` file -> the spec's path."""
    s = os.fspath(name_or_path)
    if s.endswith(".toml") or os.sep in s or Path(s).exists():
        p = Path(s)
        if not p.is_file():
            raise InputError(s, "task spec file not found")
        return p
    if s in builtin_task_names():
        return builtin_task_path(s)
    raise InputError(
        s,
        f"unknown task; built-in tasks are {builtin_task_names()} (or give a path to a .toml spec)",
    )
