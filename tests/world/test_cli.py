"""``taskverify record`` input errors: exit code 2 and one line naming the problem."""

from __future__ import annotations

import numpy as np
import pytest

from taskverify.cli.main import main
from taskverify.dataset import write_image


def _run(capsys, *argv):
    try:
        rc = main(["record", *map(str, argv)])
    except SystemExit as exc:  # argparse refuses a bad option by exiting
        rc = exc.code
    err = capsys.readouterr().err.strip()
    return rc, err


def test_unknown_task(tmp_path, capsys):
    rc, err = _run(capsys, tmp_path / "ws", "--task", "no_such_task")
    assert rc == 2
    assert "no_such_task" in err and "unknown task" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "ws").exists()


def test_bad_condition(tmp_path, capsys):
    rc, err = _run(capsys, tmp_path / "ws", "--task", "insertion", "--condition", "rainy")
    assert rc == 2
    assert "rainy" in err and "background" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("what", ["missing", "empty", "not_images", "corrupt", "a_file"])
def test_bad_backgrounds_folder(tmp_path, capsys, what):
    folder = tmp_path / "bg"
    if what != "missing":
        folder.mkdir()
    if what == "not_images":
        (folder / "notes.txt").write_text("hello")
    if what == "corrupt":
        write_image(folder / "good.png", np.zeros((32, 32, 3), np.uint8))
        (folder / "bad.jpg").write_bytes(b"\xff\xd8 not really a jpeg")
    if what == "a_file":
        folder = tmp_path / "bg.png"
        write_image(folder, np.zeros((32, 32, 3), np.uint8))
    rc, err = _run(
        capsys,
        tmp_path / "ws",
        "--task",
        "insertion",
        "--condition",
        "background",
        "--backgrounds",
        folder,
    )
    assert rc == 2, err
    assert len(err.splitlines()) == 1
    assert ("bad.jpg" if what == "corrupt" else str(folder)) in err


def test_negative_episode_count(tmp_path, capsys):
    rc, err = _run(capsys, tmp_path / "ws", "--task", "insertion", "--episodes", "-1")
    assert rc == 2 and "--episodes" in err
    assert not (tmp_path / "ws").exists()


def test_the_simulator_prints_nothing_of_its_own():
    # PyBullet's C code prints a banner on import and on connecting; a verb's stderr must
    # stay the promised one line and its stdout the verb's own output
    import subprocess
    import sys

    code = (
        "from taskverify.tasks import load_task\n"
        "from taskverify.world.sim import PyBulletWorld\n"
        "with PyBulletWorld(load_task('insertion')) as w:\n"
        "    print('rendered', len(w.render()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "rendered 2\n"
    assert out.stderr == ""
