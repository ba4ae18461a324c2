"""The stages of the method, one module each, all of one shape (:mod:`.base`)::

    run(workspace, specs, config, progress, **options) -> StageSummary

:data:`STAGES` names them in the order they run: record, extract, synth, train, evaluate,
guide, report. The ``taskverify`` verbs of the same names each run one of them;
``taskverify demo`` runs them in order (:func:`taskverify.stages.demo.run_demo`).
Importing this package imports none of the stages' numerical libraries.
"""

from __future__ import annotations

from taskverify.stages import evaluate, extract, guide, record, report, synth, train
from taskverify.stages.base import UP_TO_DATE, Stage, StageSummary

STAGES: dict[str, Stage] = {
    "record": record.run,
    "extract": extract.run,
    "synth": synth.run,
    "train": train.run,
    "evaluate": evaluate.run,
    "guide": guide.run,
    "report": report.run,
}

__all__ = ["STAGES", "UP_TO_DATE", "Stage", "StageSummary"]
