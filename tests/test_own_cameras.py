"""The own-camera path end to end, without the simulator's ground truth: a simulated
recording plays the user's cameras (its frames exported as plain image folders and a
video, and checkerboard views), then calibrate -> import -> annotate (a box around each
part) -> extract -> synth -> train (tiny) -> assess, all through the real CLI."""

from __future__ import annotations

import json
import shutil

import numpy as np

from taskverify.cli.main import main
from taskverify.dataset import Episode, find_episodes

TINY = [
    "record.demo_frames=16",
    "record.success_captures=3",
    "record.eval_frames=4",
    "record.background_episodes=0",
    "record.workers=1",
    "extract.particles=60",
    "extract.proposals=60",
    "synth.count=24",
    "synth.demonstration_frames=false",
    "train.detector_iterations=4",
    "train.regressor_iterations=4",
    "train.val_every=4",
    "train.val_images=2",
    "train.detector_batch=2",
    "train.regressor_batch=8",
    "train.verifier_steps=2",
    "train.verifier_bank=8",
    "train.verifier_batch=4",
    "train.threads=1",
    "train.device='cpu'",
]
SETS = [a for s in TINY for a in ("--set", s)]


def _box(view: dict, pad: int = 4) -> str:
    x0, y0, x1, y1 = view["box"]
    return f"{x0 - pad},{y0 - pad},{x1 + pad},{y1 + pad}"


def test_own_recordings_go_through_every_stage(tmp_path, capsys):
    import cv2

    sim, mine = tmp_path / "sim", tmp_path / "mine"
    assert main(["record", str(sim), "--task", "toolbox", "--episodes", "0", *SETS]) == 0
    # the user's calibration: checkerboard views of the same cell, then calibrate
    argv = ["record", str(sim), "--task", "toolbox", "--calibration", "--views", "8"]
    assert main(argv) == 0
    views = sim / "calibration" / "toolbox"
    pose = json.loads((views / "truth.json").read_text())["board_pose"]
    argv = ["calibrate", str(mine), "--task", "toolbox", "--board", "9x6", "--square", "0.02"]
    argv += [f"--images=base={views / 'base'}", f"--images=side={views / 'side'}"]
    assert main([*argv, f"--board-pose={','.join(map(str, pose))}"]) == 0
    for kind in ("demo", "success"):
        for ep in find_episodes(sim / "recordings" / "toolbox" / kind):
            # the user's files: base as a folder of images, side as a video
            src = tmp_path / "files" / kind / ep.root.name
            (src / "base").mkdir(parents=True)
            for i in range(len(ep)):
                shutil.copy(ep.root / ep.frames[i]["images"]["base"], src / "base" / f"{i:04d}.jpg")
            h, w = ep.image(0, "side").shape[:2]
            video = cv2.VideoWriter(
                str(src / "side.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h)
            )
            for i in range(len(ep)):
                video.write(np.ascontiguousarray(ep.image(i, "side")[..., ::-1]))
            video.release()
            argv = ["import", str(mine), "--task", "toolbox", "--kind", kind]
            argv += ["--instance", ep.instance, "--name", ep.root.name]
            argv += ["--camera", f"base={src / 'base'}", "--camera", f"side={src / 'side.avi'}"]
            assert main(argv) == 0
            # the user draws a box around each part in the first frame of each camera
            truth = ep.truth(0)["views"]
            mine_ep = mine / "recordings" / "toolbox" / kind / ep.root.name
            for cam in ep.cameras:
                argv = ["annotate", str(mine_ep), "--camera", cam]
                if kind == "demo":
                    argv += [f"--object={_box(truth[cam]['object'])}"]
                    argv += [f"--target={_box(truth[cam]['target'])}"]
                else:
                    argv += [f"--object={_box(truth[cam]['success'])}"]
                assert main(argv) == 0
    for ep in find_episodes(mine / "recordings" / "toolbox" / "demo"):
        assert ep.truth(0) is None  # nothing of the simulator's truth came along
    assert main(["extract", str(mine), "--task", "toolbox", "--workers", "1", *SETS]) == 0
    assert main(["synth", str(mine), "--task", "toolbox", "--workers", "1", *SETS]) == 0
    assert main(["train", str(mine), "--task", "toolbox", *SETS]) == 0
    capsys.readouterr()
    ep = Episode.load(next((mine / "recordings/toolbox/demo").iterdir()))
    frames = [f"{c}={ep.root / ep.frames[-1]['images'][c]}" for c in ep.cameras]
    assert main(["assess", str(mine / "models"), *frames, "--task", "toolbox"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["task"] == "toolbox" and status["status"] in ("success", "in_progress", "unknown")
