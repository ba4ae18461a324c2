"""``taskverify import``: your cameras' image folders and videos as an episode every stage
reads; checked against cameras.json before anything is written; a re-run skips it."""

from __future__ import annotations

import numpy as np
import pytest

from taskverify.cli.main import main
from taskverify.dataset import Episode, Workspace, write_cameras, write_image
from tests.untrained import CAMS, H, W


@pytest.fixture
def sources(tmp_path):
    """Five frames of each camera: ``base`` as a folder of PNGs, ``side`` as a video."""
    import cv2

    rng = np.random.default_rng(5)
    noise = [rng.integers(0, 255, (H, W, 3), np.uint8) for _ in range(5)]
    frames = [cv2.GaussianBlur(f, (0, 0), 3) for f in noise]  # smooth: a video keeps it
    for i, f in enumerate(frames):
        write_image(tmp_path / "base" / f"f{i:02d}.png", f)
    video = cv2.VideoWriter(str(tmp_path / "side.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 5, (W, H))
    for f in frames:
        video.write(np.ascontiguousarray(f[..., ::-1]))
    video.release()
    ws = tmp_path / "ws"
    write_cameras(Workspace(ws).cameras_json("insertion"), CAMS)
    return tmp_path, frames


def _import(tmp_path, *extra):
    argv = ["import", str(tmp_path / "ws"), "--task", "insertion", "--kind", "demo"]
    argv += ["--instance", "red_square_peg", "--camera", f"base={tmp_path / 'base'}"]
    argv += ["--camera", f"side={tmp_path / 'side.avi'}", "--name", "ep-00", *extra]
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_folders_and_videos_become_an_episode(sources, capsys):
    tmp_path, frames = sources
    assert _import(tmp_path, "--every", "2") == 0
    ep = Episode.load(tmp_path / "ws/recordings/insertion/demo/ep-00")
    assert len(ep) == 3 and ep.split == "learned" and ep.cameras == ["base", "side"]
    np.testing.assert_array_equal(ep.image(1, "base"), frames[2])  # PNG: exact
    assert np.abs(ep.image(1, "side").astype(int) - frames[2]).mean() < 10  # MJPG: close
    assert [fr["time"] for fr in ep.frames] == [0.0, 0.2, 0.4]
    assert ep.frames[0].get("truth") is None
    assert "3 frames" in capsys.readouterr().out
    assert _import(tmp_path) == 0  # a re-run leaves it as it is
    assert "already imported" in capsys.readouterr().out
    assert len(Episode.load(tmp_path / "ws/recordings/insertion/demo/ep-00")) == 3


@pytest.mark.parametrize("what", ["no_cameras_json", "camera_missing", "wrong_size", "instance"])
def test_bad_imports_write_no_episode(sources, capsys, what):
    tmp_path, _ = sources
    extra = []
    if what == "no_cameras_json":
        (tmp_path / "ws/recordings/insertion/cameras.json").unlink()
    elif what == "camera_missing":
        write_cameras(
            tmp_path / "ws/recordings/insertion/cameras.json", {**CAMS, "top": CAMS["base"]}
        )
    elif what == "wrong_size":
        write_image(tmp_path / "base" / "f00.png", np.zeros((H + 1, W, 3), np.uint8))
    else:
        extra = ["--instance", "no_such_peg"]
    assert _import(tmp_path, *extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert not (tmp_path / "ws/recordings/insertion/demo/ep-00/episode.json").exists()


def test_label_marks_the_done_frames_evaluate_reads(sources, capsys):
    tmp_path, _ = sources
    assert _import(tmp_path) == 0
    ep_dir = tmp_path / "ws/recordings/insertion/demo/ep-00"
    assert main(["label", str(ep_dir), "--success", "1-2,4"]) == 0
    ep = Episode.load(ep_dir)
    assert [ep.truth(i)["success"] for i in range(len(ep))] == [False, True, True, False, True]
    before = (ep_dir / "episode.json").read_bytes()
    for bad in ("3-9", "x", "2-1"):
        assert main(["label", str(ep_dir), "--success", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--success" in err[0]
    assert (ep_dir / "episode.json").read_bytes() == before
