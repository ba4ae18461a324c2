"""Task specs of a real cell (no simulator fields) and the specs a workspace keeps: what
each verb reads without --task, what it refuses, and that a refusal writes nothing.

Everything runs in-process on hand-made workspaces (two-frame episodes, no simulator
run); the stages themselves are stubbed where only the tasks they are given matter."""

from __future__ import annotations

import re
import tomllib
from importlib import resources
from pathlib import Path

import pytest

from taskverify.cli.main import main
from taskverify.dataset import Workspace
from taskverify.errors import InputError
from taskverify.tasks import load_task, parse_task, simulator_gaps
from tests.test_bad_input import refused, run, snapshot
from tests.untrained import write_tiny_episode

DOCS = Path(__file__).resolve().parents[1] / "docs"


def real_cell_spec(folder: Path) -> Path:
    """The minimal real-cell spec of docs/own-cameras.md, written to ``my_task.toml``."""
    page = (DOCS / "own-cameras.md").read_text(encoding="utf-8")
    section = page.split("## The task spec of a real cell", 1)[1]
    text = re.search(r"```toml\n(.*?)```", section, re.S).group(1)
    path = folder / "my_task.toml"
    path.write_text(text, encoding="utf-8")
    return path


def variant(folder: Path, old: str, new: str, name: str = "variant.toml") -> Path:
    """The built-in insertion spec with one edit."""
    text = (resources.files("taskverify.tasks") / "insertion.toml").read_text()
    assert old in text
    path = folder / name
    path.write_text(text.replace(old, new, 1))
    return path


# ------------------------------------------------------------------------------ the spec
def test_the_documented_real_cell_spec_parses_and_validates(tmp_path, capsys):
    path = real_cell_spec(tmp_path)
    spec = load_task(path)
    assert spec.name == "my_task" and [c.name for c in spec.cameras] == ["base", "side"]
    assert spec.cameras[0].eye is None and spec.instances[0].object.shape is None
    assert spec.target_position is None and spec.goal_offset is None
    assert simulator_gaps(spec)[0] == ("cameras[0].eye", "camera 'base' has no eye")
    assert main(["validate", str(path)]) == 0
    assert "for your own cameras, not the simulator" in capsys.readouterr().out
    assert main(["tasks", str(path)]) == 0
    assert "- red_peg [learned]\n" in capsys.readouterr().out


def test_a_part_may_not_give_sizes_without_a_shape():
    doc = tomllib.loads(load_task("insertion").text)
    del doc["instances"][0]["object"]["shape"]
    with pytest.raises(InputError, match=r"instances\[0\]\.object\.size: sizes go with a shape"):
        parse_task(doc, "bad.toml")


def test_a_spec_parsed_from_a_document_keeps_a_text_that_reads_back():
    doc = tomllib.loads(load_task("toolbox").text)
    doc["parameters"] = {"odd key": 1.5e-7}
    spec = parse_task(doc, "<made in python>")
    assert parse_task(tomllib.loads(spec.text), "x") == spec


@pytest.mark.parametrize(
    "verb, extra",
    [("record", ["--set", "record.workers=1"]), ("guide", ["--trials", "1"])],
)
def test_record_and_guide_refuse_a_real_cell_spec_and_write_nothing(tmp_path, capsys, verb, extra):
    spec = real_cell_spec(tmp_path)
    ws = tmp_path / "ws"
    write_tiny_episode(ws)
    line = refused(
        capsys, tmp_path, verb, ws, "--task", spec, *extra, names="my_task.toml: cameras[0].eye"
    )
    assert f"{verb} needs the simulator fields" in line
    new = tmp_path / "new"
    refused(capsys, tmp_path, verb, new, "--task", spec, *extra, names="cameras[0].eye")
    assert not new.exists()


def test_guide_refuses_a_workspace_of_a_real_cell_without_being_told_its_task(tmp_path, capsys):
    ws = Workspace(tmp_path / "ws")
    write_tiny_episode(ws.root, task="my_task")
    ws.keep_spec(load_task(real_cell_spec(tmp_path)))
    line = refused(capsys, ws.root, "guide", ws.root, names="cameras[0].eye")
    assert "guide needs the simulator fields" in line


# ------------------------------------------------------------------------------ defaults
def _two_task_workspace(root: Path) -> Workspace:
    """A workspace of insertion and toolbox, each with its kept spec and one episode."""
    ws = Workspace(root)
    for task in ("toolbox", "insertion"):
        write_tiny_episode(root, task=task)
        ws.keep_spec(load_task(task))
    return ws


STAGES = {  # verb -> (module the CLI imports the stage from, the stage's name there)
    "extract": ("taskverify.stages.extract", "run"),
    "synth": ("taskverify.stages.synth", "run"),
    "train": ("taskverify.stages.train", "run"),
}


def _stub_stage(monkeypatch, verb: str) -> list:
    """Replace ``verb``'s stage by one that records the specs it is given."""
    import importlib

    from taskverify.stages.base import StageSummary

    module, name = STAGES[verb]
    seen: list = []

    def stage(ws, specs, *args, **kwargs):
        seen.append([s.name for s in specs])
        details = {"skipped": True}
        if verb == "extract":
            details = {s.name: {"skipped": True, "folder": ws.extraction(s.name)} for s in specs}
        return StageSummary(verb, (), (), 0.0, "up to date", True, details)

    monkeypatch.setattr(importlib.import_module(module), name, stage)
    return seen


@pytest.mark.parametrize("verb", sorted(STAGES))
def test_a_verb_without_task_works_on_the_workspace_s_own_tasks(
    tmp_path, capsys, monkeypatch, verb
):
    ws = _two_task_workspace(tmp_path / "ws")
    seen = _stub_stage(monkeypatch, verb)
    workers = [] if verb == "train" else ["--workers", "1"]
    assert main([verb, str(ws.root), *workers]) == 0
    assert seen == [["insertion", "toolbox"]]  # not plier_strip, the third built-in task


def test_a_task_of_your_own_is_named_by_its_name_once_kept(tmp_path, capsys, monkeypatch):
    ws = Workspace(tmp_path / "ws")
    write_tiny_episode(ws.root, task="my_task")
    spec = load_task(real_cell_spec(tmp_path))
    ws.keep_spec(spec)
    assert (ws.tasks_dir / "my_task.toml").read_text() == spec.text  # as given
    assert ws.task_specs() == [spec] and ws.task_spec("my_task") == spec
    seen = _stub_stage(monkeypatch, "synth")
    assert main(["synth", str(ws.root), "--task", "my_task", "--workers", "1"]) == 0
    assert main(["synth", str(ws.root), "--workers", "1"]) == 0
    assert seen == [["my_task"], ["my_task"]]


def test_a_workspace_from_before_kept_specs_defaults_to_its_recorded_tasks(tmp_path, capsys):
    ws = Workspace(tmp_path / "ws")
    write_tiny_episode(ws.root, task="toolbox")
    assert [s.name for s in ws.task_specs()] == ["toolbox"]
    write_tiny_episode(ws.root, task="mine")  # not built in, and no spec kept
    with pytest.raises(InputError, match="pass its spec with --task FILE.toml"):
        ws.task_specs()


def test_guide_leaves_out_the_toolbox_by_default(tmp_path):
    from taskverify.control.trials import default_guided_tasks

    ws = _two_task_workspace(tmp_path / "ws")
    assert [s.name for s in default_guided_tasks(ws)] == ["insertion"]
    empty = Workspace(tmp_path / "empty")
    assert [s.name for s in default_guided_tasks(empty)] == ["insertion", "plier_strip"]


# ------------------------------------------------------------------------------ refusals
@pytest.mark.parametrize(
    "verb, extra",
    [
        ("record", ["--set", "record.workers=1"]),
        ("extract", ["--workers", "1"]),
        ("synth", ["--workers", "1"]),
        ("guide", ["--trials", "1"]),
        ("import", ["--kind", "demo", "--instance", "red_square_peg", "--camera", "base=b/"]),
    ],
)
def test_a_spec_that_differs_from_the_kept_one_of_its_name_is_refused(
    tmp_path, capsys, verb, extra
):
    ws = _two_task_workspace(tmp_path / "ws")
    other = variant(tmp_path, "clearance = 0.001", "clearance = 0.0015")
    line = refused(capsys, tmp_path, verb, ws.root, "--task", other, *extra, names="variant.toml")
    assert "differs from the spec of 'insertion' that the workspace was made with" in line


def test_the_same_spec_in_another_file_and_a_task_named_twice(tmp_path, capsys):
    ws = _two_task_workspace(tmp_path / "ws")
    same = variant(tmp_path, "# Peg-in-hole insertion.", "# my copy, same task")
    assert ws.task_spec(same) == load_task("insertion")
    with pytest.raises(InputError, match="'insertion' is given twice"):
        ws.task_specs(["insertion", str(same)])
    before = snapshot(ws.root)
    ws.keep_spec(load_task(same))  # the same task: the first copy is kept as it was
    assert snapshot(ws.root) == before
    rc, err = run(capsys, "synth", ws.root, "--task", "no_such_task")
    assert rc == 2 and "the workspace's tasks are ['insertion', 'toolbox']" in err
