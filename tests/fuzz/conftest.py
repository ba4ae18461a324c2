"""Valid base files the fuzz targets damage, made once per session, and the count of the
inputs each target tried (printed at the end: ``fuzz inputs tried``)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.untrained import write_tiny_episode, write_untrained_model

from .counts import TRIED


def pytest_terminal_summary(terminalreporter):
    if not TRIED:
        return
    from .strategies import EXAMPLES

    targets = sorted({t for t, _ in TRIED})
    tr = terminalreporter
    tr.section(f"fuzz inputs tried ({EXAMPLES} examples per test)")
    for t in targets:
        ok, bad = TRIED[(t, "ok")], TRIED[(t, "refused")]
        tr.write_line(f"{t:28s} {ok + bad:6d} inputs: {ok:6d} accepted, {bad:6d} refused")
    total = sum(TRIED.values())
    tr.write_line(f"{'all targets':28s} {total:6d} inputs (a failed test above is a bug found)")


@pytest.fixture(scope="session")
def base_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzzbase")


@pytest.fixture(scope="session")
def base_episode(base_dir) -> Path:
    """A two-frame episode of two 40 x 32 cameras, with masks and ground truth."""
    return write_tiny_episode(base_dir / "ws")


@pytest.fixture(scope="session")
def base_coco(base_dir) -> Path:
    from taskverify.models.toy import write_toy_coco

    return write_toy_coco(
        base_dir / "coco", 3, seed=1, width=40, height=32, length_range=(8.0, 14.0)
    )


@pytest.fixture(scope="session")
def base_checkpoints(base_dir) -> tuple[Path, list[str]]:
    """Untrained detector and regressor checkpoints of the insertion task's classes, and a
    model folder (``estimator.json``, specs, cameras, ProMP) around them."""
    root = base_dir / "model"
    return root, write_untrained_model(root)


@pytest.fixture
def scratch(tmp_path_factory) -> Path:
    """A folder the target may overwrite on every example (one per test)."""
    d = tmp_path_factory.mktemp("fuzz")
    yield d
    shutil.rmtree(d, ignore_errors=True)
