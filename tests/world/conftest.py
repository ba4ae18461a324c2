"""Shared fixtures: small task specs (one learned + one novel instance) and one tiny
recording, made once per test session."""

from __future__ import annotations

import tomllib
from importlib import resources

import pytest

from taskverify.config import RecordConfig
from taskverify.tasks import load_task, parse_task


def small_spec(task: str, names: tuple[str, ...] | None = None):
    """A built-in task with only the first learned and first novel instance (or ``names``)."""
    path = resources.files("taskverify.tasks") / f"{task}.toml"
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    insts = raw["instances"]
    if names is None:
        learned = next(i for i in insts if i["split"] == "learned")
        novel = next(i for i in insts if i["split"] == "novel")
        keep = [learned, novel]
    else:
        keep = [i for i in insts if i["name"] in names]
    raw["instances"] = keep
    return parse_task(raw, f"<small {task}>")


TINY = RecordConfig(
    demos_per_instance=1,
    demo_frames=3,
    success_captures=2,
    eval_episodes_per_instance=1,
    eval_frames=4,
    background_episodes=0,
    workers=1,
)


@pytest.fixture(scope="session")
def insertion():
    return load_task("insertion")


@pytest.fixture(scope="session")
def tiny_recording(tmp_path_factory):
    """A tiny insertion recording: (workspace root, spec, summary)."""
    from taskverify.world.record import record_task

    root = tmp_path_factory.mktemp("ws")
    spec = small_spec("insertion")
    summary = record_task(root, spec, TINY, condition="same", seed=7, progress=False)
    return root, spec, summary
