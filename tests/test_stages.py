"""The one shape of the stages (``taskverify.stages``) and the demo's driver over them."""

import dataclasses
import inspect
import json

import pytest

from taskverify.config import Config
from taskverify.dataset import Workspace
from taskverify.stages import STAGES, UP_TO_DATE, StageSummary, guide
from taskverify.stages import demo as demo_stages


def test_the_stages_in_the_order_they_run():
    assert list(STAGES) == ["record", "extract", "synth", "train", "evaluate", "guide", "report"]


@pytest.mark.parametrize("name", list(STAGES))
def test_every_stage_has_the_one_shape(name):
    params = list(inspect.signature(STAGES[name]).parameters.values())
    assert [p.name for p in params[:4]] == ["workspace", "specs", "config", "progress"]
    assert all(p.kind is p.POSITIONAL_OR_KEYWORD and p.default is p.empty for p in params[:4])
    assert all(p.kind is p.KEYWORD_ONLY and p.default is not p.empty for p in params[4:])
    assert STAGES[name].__module__ == f"taskverify.stages.{name}"


def test_a_summary_is_frozen_and_its_details_read_only():
    s = StageSummary("train", ("insertion",), (), 1.0, "done", details={"detector_s": 3.0})
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.text = "other"
    with pytest.raises(TypeError):
        s.details["detector_s"] = 0.0
    assert dict(s.details) == {"detector_s": 3.0} and not s.up_to_date


def test_guide_without_a_task_runs_no_trial(tmp_path):
    ws = Workspace(tmp_path / "ws")
    s = guide.run(ws, [], Config(), False)
    assert (s.stage, s.text, s.tasks, s.up_to_date) == ("guide", "no guided task", (), False)
    assert not ws.root.exists()


def _fake(name, up_to_date, seen):
    def run(workspace, specs, config, progress, **options):
        seen.append((name, [s.name for s in specs], options))
        text = UP_TO_DATE if up_to_date else f"{name} done"
        return StageSummary(name, (), (), 0.5, text, up_to_date)

    return run


def test_the_demo_runs_the_stages_in_order_and_keeps_the_times_of_work_done(tmp_path, monkeypatch):
    seen: list = []
    for name in STAGES:
        monkeypatch.setitem(STAGES, name, _fake(name, name in ("record", "train"), seen))
    lines: list[str] = []
    timing = demo_stages.run_demo(
        tmp_path / "ws", Config(), ["toolbox", "insertion"], log=lines.append, progress=False
    )
    assert [s[0] for s in seen] == list(STAGES)
    guided = {name: tasks for name, tasks, _ in seen}
    assert guided["synth"] == ["toolbox", "insertion"] and guided["guide"] == ["insertion"]
    assert [opts for name, _, opts in seen if opts] == [{"preview": 16}]  # synth's
    assert lines[:4] == ["[record] ...", "[record] up to date (0.5 s)", "[extract] ...",
                         "[extract] extract done (0.5 s)"]  # fmt: skip
    assert timing == {n: 0.5 for n in STAGES if n not in ("record", "train")}
    metrics = json.loads(Workspace(tmp_path / "ws").metrics_json.read_text())
    assert metrics["timing_s"] == timing


def test_the_demo_refuses_an_unknown_stage(tmp_path):
    with pytest.raises(ValueError, match="unknown stage 'fly'"):
        demo_stages.run_demo(tmp_path / "ws", Config(), ["toolbox"], ["fly"], log=print)
