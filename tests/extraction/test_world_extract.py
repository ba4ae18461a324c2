"""End to end on the simulator: a tiny ``taskverify record``, then ``taskverify extract``.

Slow (the simulator renders every frame on the CPU): ``pytest -m slow``.
"""

import pytest

from taskverify.cli.main import main
from taskverify.dataset import Workspace, read_json

pytest.importorskip("pybullet")

pytestmark = pytest.mark.slow


def test_record_then_extract_plier_strip(tmp_path, capsys):
    small = [
        "--set",
        "record.demo_frames=10",
        "--set",
        "record.success_captures=2",
        "--set",
        "record.background_episodes=0",
        "--set",
        "record.workers=1",
    ]
    assert main(["record", str(tmp_path), "--task", "plier_strip", "--episodes", "0", *small]) == 0
    capsys.readouterr()
    assert main(["extract", str(tmp_path), "--task", "plier_strip"]) == 0
    assert "extract plier_strip: done" in capsys.readouterr().out
    folder = Workspace(tmp_path).extraction("plier_strip")
    doc = read_json(folder / "trajectories.json")
    assert len(doc["demos"]) == 3 and all(len(d["frames"]) == 10 for d in doc["demos"])
    assert len(doc["success"]) >= 1
    acc = read_json(folder / "accuracy.json")["plier_strip"]
    assert acc["lost_fraction"] <= 0.1
    # the estimator's own errors (the annotation's offset removed) are small
    assert acc["tracking_orientation_rad"] < 0.05
    assert acc["tracking_relative_position_mm"] < 10.0
    cut = read_json(folder / "cutouts.json")
    assert {e["role"] for e in cut} == {"object", "target", "success"}
