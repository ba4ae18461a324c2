"""The real `taskverify` entry point, run as a subprocess: help, exit codes, messages."""

import json
import subprocess
import sys
from importlib import resources

import pytest

from taskverify.dataset import write_cameras, write_coco
from taskverify.geometry import PinholeCamera


def tv(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "taskverify.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=120,
    )


def test_help_lists_verbs():
    r = tv("--help")
    assert r.returncode == 0
    for verb in ("demo", "record", "validate", "tasks"):
        assert verb in r.stdout
    for verb in ("demo", "record", "validate", "tasks"):
        assert tv(verb, "--help").returncode == 0


def test_usage_error_is_one_line_exit_2():
    r = tv("no-such-verb")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "invalid choice" in r.stderr


def one_line_error(r, *needles):
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def test_malformed_task_spec(tmp_path):
    text = (resources.files("taskverify.tasks") / "insertion.toml").read_text()
    p = tmp_path / "bad.toml"
    p.write_text(text.replace("hole_depth = 0.040", "hole_depth = -1", 1))
    one_line_error(tv("validate", p), "bad.toml", "instances[0].target.hole_depth")
    one_line_error(tv("tasks", p), "bad.toml", "hole_depth")


def test_missing_camera_in_cameras_json(tmp_path):
    p = tmp_path / "cameras.json"
    write_cameras(
        p,
        {
            "base": PinholeCamera.look_at("base", [1, 0, 1], [0, 0, 0]),
            "side": PinholeCamera.look_at("side", [0, 1, 1], [0, 0, 0]),
        },
    )
    doc = json.loads(p.read_text())
    doc["cameras"]["side"].pop("K")
    p.write_text(json.dumps(doc))
    one_line_error(tv("validate", p), "cameras.json", "cameras.side.K", "missing")


def test_truncated_annotation_file(tmp_path):
    p = tmp_path / "annotations.json"
    write_coco(
        p,
        [{"id": 1, "file_name": "a.jpg", "width": 4, "height": 4}],
        [],
        [{"id": 1, "name": "peg"}],
    )
    p.write_text(p.read_text()[:-10])
    one_line_error(tv("validate", p), "annotations.json", "truncated")


def test_validate_ok_and_tasks_listing(tmp_path):
    r = tv("tasks")
    assert r.returncode == 0 and "insertion" in r.stdout and "plier_strip" in r.stdout
    spec = resources.files("taskverify.tasks") / "toolbox.toml"
    r = tv("validate", spec)
    assert r.returncode == 0 and "toolbox" in r.stdout


@pytest.mark.parametrize("args", [("tasks", "nonexistent_task"), ("validate", "nowhere.json")])
def test_bad_names(args):
    one_line_error(tv(*args))
