"""The one shape of a stage: ``run(workspace, specs, config, progress, **options)``
returning a :class:`StageSummary`.

A stage reads the outputs of the stages before it from the workspace and writes its own
there; it is resumable (work whose outputs exist for the same config is skipped). The
four positional arguments are the same for every stage; what only one stage takes (the
number of processes, a folder of backgrounds, several model folders, ...) is a keyword
argument of that stage's ``run``, named in its docstring.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Protocol

from taskverify.config import Config
from taskverify.dataset import Workspace
from taskverify.tasks import TaskSpec

UP_TO_DATE = "up to date"  # the text of a stage that had nothing to do


@dataclass(frozen=True)
class StageSummary:
    """What one run of a stage did.

    Attributes
    ----------
    stage : str
        The stage's name (a key of :data:`taskverify.stages.STAGES`).
    tasks : tuple of str
        The tasks it ran for.
    paths : tuple of Path
        The files and folders it wrote (or found up to date).
    seconds : float
        Wall-clock time of the run.
    text : str
        One line saying what it did, as ``taskverify demo`` prints it after ``[stage]``
        (:data:`UP_TO_DATE` when there was nothing to do).
    up_to_date : bool
        True when every output was already there for this config: nothing was done, and
        the time is not the stage's (``taskverify demo`` keeps the time of the run that
        did the work).
    details : mapping
        The stage's own results, read-only (each stage's ``run`` says what they are); the
        verbs print their lines from them.
    """

    stage: str
    tasks: tuple[str, ...]
    paths: tuple[Path, ...]
    seconds: float
    text: str
    up_to_date: bool = False
    details: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "details", MappingProxyType(dict(self.details)))

    @classmethod
    def since(
        cls,
        started: float,
        stage: str,
        specs: Iterable[TaskSpec],
        paths: Iterable[Path],
        text: str,
        up_to_date: bool = False,
        details: Mapping[str, Any] | None = None,
    ) -> StageSummary:
        """The summary of a run that began at ``time.perf_counter() == started``."""
        return cls(
            stage=stage,
            tasks=tuple(s.name for s in specs),
            paths=tuple(Path(p) for p in paths),
            seconds=time.perf_counter() - started,
            text=text,
            up_to_date=up_to_date,
            details=details or {},
        )


class Stage(Protocol):
    """A stage's ``run``: the outputs of one stage for ``specs`` in ``workspace``.

    Parameters
    ----------
    workspace : Workspace
    specs : sequence of TaskSpec
        The tasks, as the workspace keeps them (:meth:`Workspace.task_specs`).
    config : Config
        The whole config; each stage reads its own section (and ``seed``).
    progress : bool
        Show progress bars on stderr.
    **options
        The stage's own keyword arguments.
    """

    def __call__(
        self,
        workspace: Workspace,
        specs: Sequence[TaskSpec],
        config: Config,
        progress: bool,
        **options: Any,
    ) -> StageSummary: ...
