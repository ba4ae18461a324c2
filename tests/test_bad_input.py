"""Bad input for every verb of the command line and the public API: exit code 2 (or
InputError), one line on stderr naming the file (or option) and the problem, no traceback,
and nothing already in the workspace overwritten or deleted.

Everything runs in-process on tiny hand-made inputs (untrained 40 x 32 models, two-frame
episodes), so the module takes seconds.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
import zlib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from taskverify.cli.main import main
from taskverify.dataset import Workspace, write_image, write_json
from taskverify.errors import InputError
from taskverify.status import TaskStatusEstimator
from tests.untrained import H, W, write_tiny_episode, write_untrained_model

TINY_TRAIN = [
    "--set",
    "train.detector_iterations=2",
    "--set",
    "train.regressor_iterations=2",
    "--set",
    "train.verifier_steps=2",
    "--set",
    "train.verifier_bank=8",
    "--set",
    "train.verifier_batch=4",
    "--set",
    "train.threads=1",
    "--set",
    "train.device='cpu'",
]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A model folder and a workspace with one demo and one eval episode (insertion)."""
    root = tmp_path_factory.mktemp("bad_input")
    write_untrained_model(root / "model")
    write_tiny_episode(root / "ws", kind="demo")
    write_tiny_episode(root / "ws", kind="eval")
    return root


def snapshot(root: Path) -> dict[str, str]:
    """Content hash of every file under ``root``."""
    if not root.exists():
        return {}
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def run(capsys, *argv) -> tuple[int, str]:
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse refuses a bad option by exiting
        rc = exc.code
    return rc, capsys.readouterr().err.strip()


def refused(capsys, guard: Path, *argv, names: str, says: str = "") -> str:
    """Run the CLI; assert exit 2, one line naming ``names``, and nothing under ``guard``
    changed or removed (new files are allowed only where the verb makes its outputs)."""
    before = snapshot(guard)
    rc, err = run(capsys, *argv)
    assert rc == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err
    assert names in lines[0], lines[0]
    assert says.lower() in lines[0].lower(), lines[0]
    after = snapshot(guard)
    changed = [k for k, v in before.items() if after.get(k) != v]
    assert changed == [], f"{argv[0]} changed or removed {changed}"
    return lines[0]


def png_bomb(path: Path) -> None:
    """A valid PNG header claiming 100000 x 100000 pixels (never decoded)."""
    ihdr = struct.pack(">IIBBBBB", 100000, 100000, 8, 2, 0, 0, 0)
    chunk = b"IHDR" + ihdr
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + chunk + struct.pack(">I", zlib.crc32(chunk))
    )


# ------------------------------------------------------------------------------ assess
@pytest.mark.parametrize(
    "what, says",
    [
        ("truncated", "truncated"),
        ("wrong_size", "expected 40 x 32"),
        ("text", "not an image"),
        ("empty", "empty"),
        ("bomb", "over the"),
        ("missing", "not found"),
    ],
)
def test_assess_bad_image(built, tmp_path, capsys, what, says):
    good = tmp_path / "good.png"
    write_image(good, np.zeros((H, W, 3), np.uint8))
    bad = tmp_path / f"bad_{what}.png"
    if what == "truncated":
        bad.write_bytes(good.read_bytes()[:50])
    elif what == "wrong_size":
        write_image(bad, np.zeros((64, 64, 3), np.uint8))
    elif what == "text":
        bad.write_text("hello, not a picture")
    elif what == "empty":
        bad.write_bytes(b"")
    elif what == "bomb":
        png_bomb(bad)
    refused(
        capsys,
        tmp_path,
        "assess",
        built / "model",
        f"base={good}",
        f"side={bad}",
        names=bad.name,
        says=says,
    )


def test_assess_refuses_unnamed_images_of_several_cameras(built, tmp_path, capsys):
    good = tmp_path / "good.png"
    write_image(good, np.zeros((H, W, 3), np.uint8))
    refused(
        capsys, tmp_path, "assess", built / "model", good, good, names="good.png", says="CAMERA="
    )


@pytest.mark.parametrize("device", ["foo", "cuda:x", "cuda:99"])
def test_assess_refuses_a_device_this_machine_lacks(built, tmp_path, capsys, device):
    import torch

    if device == "cuda:99" and not torch.cuda.is_available():
        device = "cuda"  # no CUDA at all here: the plain name is refused too
    good = tmp_path / "good.png"
    write_image(good, np.zeros((H, W, 3), np.uint8))
    refused(
        capsys,
        tmp_path,
        "assess",
        built / "model",
        f"base={good}",
        "--device",
        device,
        names="--device",
    )


def test_assess_unknown_camera_names_the_argument(built, tmp_path, capsys):
    good = tmp_path / "good.png"
    write_image(good, np.zeros((H, W, 3), np.uint8))
    refused(capsys, tmp_path, "assess", built / "model", f"top={good}", names="top=", says="camera")


@pytest.mark.parametrize("what", ["version", "nan", "missing", "other_classes", "foreign_task"])
def test_assess_bad_model_folder(built, tmp_path, capsys, what):
    model = tmp_path / "model"
    shutil.copytree(built / "model", model)
    img = tmp_path / "a.png"
    write_image(img, np.zeros((H, W, 3), np.uint8))
    man = json.loads((model / "estimator.json").read_text())
    names = "estimator.json"
    if what == "version":
        man["version"] = 99
    elif what == "nan":
        (model / "estimator.json").write_text(json.dumps(man).replace("0.7", "NaN"))
    elif what == "missing":
        (model / "estimator.json").unlink()
    elif what == "other_classes":  # the detector was trained for another task's classes
        cfg = json.loads((model / "detector" / "config.json").read_text())
        cfg["class_names"] = ["toolbox/tray", "toolbox/lid", "toolbox/closed"]
        (model / "detector" / "config.json").write_text(json.dumps(cfg))
        names = "config.json"
    elif what == "foreign_task":  # a path outside the model folder
        man["tasks"] = ["../../etc/passwd"]
    if what in ("version", "foreign_task"):
        (model / "estimator.json").write_text(json.dumps(man))
    refused(capsys, model, "assess", model, f"base={img}", f"side={img}", names=names)


@pytest.mark.parametrize(
    "frame",
    [
        np.zeros((H, W, 4), np.uint8),  # RGBA
        np.zeros((H, W), np.uint8),  # grey
        np.zeros((H, W, 3), np.float32),  # float
        np.zeros((W, H, 3), np.uint8),  # transposed
        np.zeros((0, 0, 3), np.uint8),
        "image.png",
    ],
    ids=["rgba", "grey", "float", "transposed", "empty", "path"],
)
def test_api_assess_refuses_bad_frames(built, frame):
    est = TaskStatusEstimator.load(built / "model")
    good = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(InputError, match="side") as exc:
        est.assess({"base": good, "side": frame})
    assert "\n" not in str(exc.value)


def test_api_assess_accepts_good_frames(built):
    est = TaskStatusEstimator.load(built / "model")
    good = np.zeros((H, W, 3), np.uint8)
    status = est.assess({"base": good, "side": good})
    assert status.status in ("success", "in_progress", "unknown")


# ------------------------------------------------------------------------------ workspaces
def _workspace(built, tmp_path) -> Path:
    ws = tmp_path / "ws"
    shutil.copytree(built / "ws", ws)
    return ws


VERBS_ON_WORKSPACE = [
    ("record", ["--task", "insertion", "--set", "record.workers=1"]),
    ("extract", []),
    ("synth", ["--workers", "1"]),
    ("train", TINY_TRAIN),
    ("evaluate", ["--task", "insertion"]),
    ("guide", ["--task", "insertion"]),
    ("report", []),
]


@pytest.mark.parametrize("verb, extra", VERBS_ON_WORKSPACE, ids=[v for v, _ in VERBS_ON_WORKSPACE])
def test_workspace_of_another_version(built, tmp_path, capsys, verb, extra):
    ws = _workspace(built, tmp_path)
    write_json(ws / "workspace.json", {"version": 7, "profile": "quick", "seed": 0})
    refused(capsys, ws, verb, ws, *extra, names="workspace.json", says="version")


@pytest.mark.parametrize(
    "verb, extra, names",
    [
        ("extract", [], "recordings"),
        ("synth", ["--workers", "1"], "workspace.json"),
        ("train", TINY_TRAIN, "workspace.json"),
        ("evaluate", [], "workspace.json"),
        ("report", [], "workspace.json"),
        ("validate", [], "empty"),
    ],
)
def test_empty_folder(tmp_path, capsys, verb, extra, names):
    folder = tmp_path / "empty"
    folder.mkdir()
    refused(capsys, folder, verb, folder, *extra, names=names)


def test_record_bad_config_file(tmp_path, capsys):
    cfg = tmp_path / "my.toml"
    cfg.write_text("[record]\ndemo_frames = = 3\n")
    refused(
        capsys, tmp_path, "record", tmp_path / "ws", "--task", "insertion", "--config", cfg,
        names="my.toml", says="TOML",
    )  # fmt: skip
    cfg.write_text("[guide]\nmax_step_m = nan\n")
    refused(
        capsys, tmp_path, "record", tmp_path / "ws", "--task", "insertion", "--config", cfg,
        names="my.toml", says="finite",
    )  # fmt: skip


@pytest.mark.parametrize(
    "option, says",
    [
        ("guide.max_step_m=nan", "finite"),
        ("guide.max_step_m=inf", "finite"),
        ("record.demo_frames=-3", "from 0 to"),
        ("train.checkpoint_every=0", "from 1 to"),
        ("train.no_such_field=1", "unknown field"),
        ("nonsense", "SECTION.FIELD=VALUE"),
    ],
)
def test_bad_set_option(tmp_path, capsys, option, says):
    refused(
        capsys, tmp_path, "record", tmp_path / "ws", "--task", "insertion", "--set", option,
        names="--set", says=says,
    )  # fmt: skip
    assert not (tmp_path / "ws").exists()


@pytest.mark.parametrize(
    "edit, says",
    [
        (lambda t: t.replace("clearance = 0.001", "clearance = nan").encode(), "clearance"),
        (lambda t: t[: len(t) // 3].encode(), "TOML"),
        (lambda t: t.replace('name = "insertion"', 'name = "../../x"').encode(), "plain name"),
        (lambda t: b"\xff\xfe" + t.encode(), "cannot read"),
    ],
    ids=["nan", "truncated", "path_name", "binary"],
)
def test_bad_task_spec(tmp_path, capsys, edit, says):
    text = (resources.files("taskverify.tasks") / "insertion.toml").read_text()
    spec = tmp_path / "mine.toml"
    spec.write_bytes(edit(text))
    for verb, extra in (("record", [tmp_path / "ws"]), ("validate", []), ("tasks", [])):
        args = [verb, *extra, spec] if verb != "record" else [verb, *extra, "--task", spec]
        refused(capsys, tmp_path, *args, names="mine.toml", says=says)
    assert not (tmp_path / "ws").exists()


def test_extract_truncated_frame(built, tmp_path, capsys):
    ws = _workspace(built, tmp_path)
    png = ws / "recordings/insertion/demo/ep-00/side/000001.png"
    png.write_bytes(png.read_bytes()[:100])
    refused(capsys, ws, "extract", ws, "--task", "insertion", names="000001.png")


def test_extract_episode_of_another_version(built, tmp_path, capsys):
    ws = _workspace(built, tmp_path)
    p = ws / "recordings/insertion/demo/ep-00/episode.json"
    doc = json.loads(p.read_text())
    doc["version"] = 3
    p.write_text(json.dumps(doc))
    refused(capsys, ws, "extract", ws, "--task", "insertion", names="episode.json", says="version")


def test_extract_episode_path_outside_the_workspace(built, tmp_path, capsys):
    ws = _workspace(built, tmp_path)
    p = ws / "recordings/insertion/demo/ep-00/episode.json"
    doc = json.loads(p.read_text())
    doc["frames"][0]["images"]["base"] = "../../../../../etc/passwd"
    p.write_text(json.dumps(doc))
    refused(capsys, ws, "extract", ws, "--task", "insertion", names="episode.json", says="inside")


# ------------------------------------------------------------------------------ synth, train
def _extracted(built, tmp_path) -> Path:
    """A workspace whose extraction outputs exist (hand-made) and an old synth output."""
    ws = _workspace(built, tmp_path)
    ext = ws / "extraction" / "insertion"
    write_json(ext / "trajectories.json", {"task": "insertion", "demos": []})
    write_json(ext / "cutouts.json", [])
    write_json(ws / "synth" / "annotations.json", {"images": [], "annotations": [], "x": 1})
    write_json(ws / "synth" / "done.json", {"config_hash": "old"})
    return ws


@pytest.mark.parametrize(
    "what, names, says",
    [
        ("no_extraction", "cutouts.json", "taskverify extract"),
        ("truncated", "trajectories.json", "truncated"),
        ("not_an_object", "trajectories.json", "expected"),
        ("count", "--count", "must be in [1,"),
        ("backgrounds", "bg", "no images"),
        ("episode_outside", "demos[0].episode", "stay inside"),
        ("huge_centre", "[0].center", "not a pixel position"),
        ("huge_track", "trajectories.json", "pixel position"),
    ],
)
def test_synth_bad_input_keeps_the_old_dataset(built, tmp_path, capsys, what, names, says):
    ws = _extracted(built, tmp_path)
    ext = ws / "extraction" / "insertion"
    extra = []
    view = {"x": 10.0, "y": 12.0, "theta": 0.0, "scale": 1.0}
    demo = {
        "instance": "red_square_peg",
        "episode": "recordings/insertion/demo/ep-00",
        "frames": [{"index": 0, "phase": 0.0, "views": {"base": {"object": view, "target": view}}}],
    }
    cut = {
        "role": "object", "camera": "base", "instance": "red_square_peg",
        "file": "cutouts/a.png", "center": [5.0, 5.0], "theta": 0.0,
    }  # fmt: skip
    if what == "episode_outside":
        write_json(ext / "trajectories.json", {"demos": [demo | {"episode": "../../outside"}]})
    elif what == "huge_centre":
        write_json(ext / "trajectories.json", {"demos": [demo]})
        write_json(ext / "cutouts.json", [cut | {"center": [1e300, 1e300]}])
    elif what == "huge_track":
        big = view | {"x": 1e300}
        frames = [{"index": 0, "phase": 0.0, "views": {"base": {"object": big, "target": view}}}]
        write_json(ext / "trajectories.json", {"demos": [demo | {"frames": frames}]})
    if what == "no_extraction":
        shutil.rmtree(ws / "extraction")
    elif what == "truncated":
        (ext / "trajectories.json").write_text('{"task": "insertion", "demos": [')
    elif what == "not_an_object":
        (ext / "trajectories.json").write_text("[1, 2, 3]")
    elif what == "count":
        extra = ["--count", "0"]
    elif what == "backgrounds":
        (tmp_path / "bg").mkdir()
        extra = ["--backgrounds", tmp_path / "bg"]
    refused(
        capsys, ws, "synth", ws, "--task", "insertion", "--workers", "1", *extra,
        names=names, says=says,
    )  # fmt: skip


@pytest.mark.parametrize(
    "what, names",
    [("missing", "annotations.json"), ("truncated", "annotations.json"), ("image", ".jpg")],
)
def test_train_bad_input_keeps_the_old_model(built, tmp_path, capsys, what, names):
    from taskverify.models.toy import write_toy_coco

    ws = _workspace(built, tmp_path)
    shutil.copytree(built / "model", ws / "models")  # a model from an earlier run
    coco = write_toy_coco(ws / "synth", 3, seed=0, width=W, height=H, length_range=(8.0, 14.0))
    coco.rename(ws / "synth" / "annotations.json")
    ann = ws / "synth" / "annotations.json"
    if what == "missing":
        ann.unlink()
    elif what == "truncated":
        ann.write_text(ann.read_text()[:-20])
    elif what == "image":
        for jpg in (ws / "synth" / "images").glob("*.jpg"):
            jpg.write_bytes(jpg.read_bytes()[:200])
    # the toy set has the classes of the three built-in tasks
    tasks = ["--task", "insertion", "--task", "toolbox", "--task", "plier_strip"]
    refused(capsys, ws / "models", "train", ws, *tasks, *TINY_TRAIN, names=names)


# ------------------------------------------------------------------------------ evaluate etc.
@pytest.mark.parametrize(
    "what", ["no_model", "other_task", "bad_metrics", "bad_truth", "wrong_size_frame"]
)
def test_evaluate_bad_input(built, tmp_path, capsys, what):
    ws = _workspace(built, tmp_path)
    shutil.copytree(built / "model", ws / "models")
    task, names, says = "insertion", "", ""
    if what == "no_model":
        shutil.rmtree(ws / "models")
        names, says = "models", "not found"
    elif what == "other_task":  # a model for insertion, asked about the toolbox
        write_tiny_episode(ws, task="toolbox", kind="eval")
        task, names, says = "toolbox", "estimator.json", "trained for"
    elif what == "bad_metrics":
        write_json(ws / "evaluation" / "metrics.json", [1, 2])
        names, says = "metrics.json", "left as it is"
    elif what == "bad_truth":
        p = ws / "recordings/insertion/eval/ep-00/episode.json"
        doc = json.loads(p.read_text())
        doc["frames"][1]["truth"] = {"success": "maybe"}
        p.write_text(json.dumps(doc))
        names, says = "episode.json", "success"
    elif what == "wrong_size_frame":
        frame = ws / "recordings/insertion/eval/ep-00/side/000001.png"
        assert frame.is_file()
        write_image(frame, np.zeros((H, W + 8, 3), np.uint8))
        names, says = "000001.png", f"expected {W} x {H}"
    refused(capsys, ws, "evaluate", ws, "--task", task, names=names, says=says)


def test_evaluate_then_report_with_a_good_untrained_model(built, tmp_path, capsys):
    # the control case for the refusals above: the same inputs, unbroken, work
    ws = _workspace(built, tmp_path)
    shutil.copytree(built / "model", ws / "models")
    rc, err = run(capsys, "evaluate", ws, "--task", "insertion")
    assert rc == 0, err
    assert json.loads((ws / "evaluation" / "metrics.json").read_text())["success_f1"]


@pytest.mark.parametrize(
    "what",
    [
        "missing",
        "not_an_object",
        "bad_predictions",
        "escape",
        "box",
        "score",
        "huge_frame",
        "frame_past_the_episode",
        "guidance",
        "guidance_rate",
        "f1",
        "timing",
    ],
)
def test_report_bad_input(built, tmp_path, capsys, what):
    ws = _workspace(built, tmp_path)
    ev = ws / "evaluation"
    write_json(ev / "metrics.json", {"success_f1": {"insertion": {"all": 0.5}}})
    # an earlier report is there: a refused report must leave it whole
    write_json(ws / "report" / "report.md", {"earlier": True})
    (ws / "report" / "index.html").write_text("<html>earlier</html>")
    names = "metrics.json"
    pred = {
        "episode": "recordings/insertion/eval/ep-00",
        "frame": 0,
        "split": "learned",
        "task": "insertion",
        "status": "in_progress",
        "truth_success": False,
    }
    if what == "missing":
        (ev / "metrics.json").unlink()
    elif what == "not_an_object":
        (ev / "metrics.json").write_text('"hello"')
    elif what == "bad_predictions":
        write_json(ev / "predictions.json", [pred | {"frame": "first"}])
        names = "predictions.json"
    elif what == "escape":
        write_json(ev / "predictions.json", [pred | {"episode": "../../elsewhere"}])
        names = "predictions.json"
    elif what in ("box", "score"):
        det = {"label": "object", "score": 0.9, "box": [1, 2, 10, 12]}
        det[what] = "abc"
        write_json(ev / "predictions.json", [pred | {"detections": {"base": [det]}}])
        names = f"detections.base[0].{what}"
    elif what == "huge_frame":
        write_json(ev / "predictions.json", [pred | {"frame": 10**12}])
        names = "[0].frame"
    elif what == "frame_past_the_episode":
        write_json(ev / "predictions.json", [pred | {"frame": 5}])
        names = "predictions.json"
    elif what == "guidance":
        write_json(ev / "metrics.json", {"success_f1": {}, "guidance": "lots"})
        names = "guidance"
    elif what == "guidance_rate":
        g = {"insertion": {"same": {"trials": 5, "successes": 5, "rate": "all"}}}
        write_json(ev / "metrics.json", {"success_f1": {}, "guidance": g})
        names = "guidance.insertion.same.rate"
    elif what == "f1":
        write_json(ev / "metrics.json", {"success_f1": {"insertion": {"all": "high"}}})
        names = "success_f1.insertion.all"
    elif what == "timing":
        write_json(ev / "metrics.json", {"success_f1": {}, "timing_s": {"train": [1]}})
        names = "timing_s.train"
    refused(capsys, ws, "report", ws, names=names)


def test_guide_without_a_model(built, tmp_path, capsys):
    ws = _workspace(built, tmp_path)
    refused(capsys, ws, "guide", ws, "--task", "insertion", names="models")


def test_demo_bad_stage(tmp_path, capsys):
    refused(
        capsys, tmp_path, "demo", "--out", tmp_path / "ws", "--stages", "record,dance",
        names="--stages", says="dance",
    )  # fmt: skip
    assert not (tmp_path / "ws").exists()


def test_workspace_api_refuses_another_version(tmp_path):
    write_json(tmp_path / "workspace.json", {"version": 2})
    with pytest.raises(InputError, match=r"workspace.json: version: workspace version 2"):
        Workspace(tmp_path).check()
    with pytest.raises(InputError, match="workspace.json"):
        Workspace(tmp_path).create(seed=0)  # kept, not overwritten
    assert json.loads((tmp_path / "workspace.json").read_text()) == {"version": 2}


# ------------------------------------------------------------------------------ options
@pytest.mark.parametrize(
    "argv, option",
    [
        (["record", "{ws}", "--task", "insertion", "--seed", "-1"], "--seed"),
        (["record", "{ws}", "--task", "insertion", "--episodes", "100000"], "--episodes"),
        (["synth", "{ws}", "--preview", "-1"], "--preview"),
        (["synth", "{ws}", "--workers", "0"], "--workers"),
        (["extract", "{ws}", "--workers", "many"], "--workers"),
        (["guide", "{ws}", "--pixel-noise", "nan"], "--pixel-noise"),
        (["guide", "{ws}", "--trials", "-1"], "--trials"),
    ],
)
def test_an_option_out_of_range_is_refused_before_anything_is_written(
    tmp_path, capsys, argv, option
):
    ws = tmp_path / "ws"
    refused(capsys, tmp_path, *[a.format(ws=ws) for a in argv], names=option)
    assert not ws.exists()


# ------------------------------------------------------------------------------ record
def _spec_variant(tmp_path: Path, old: str, new: str) -> Path:
    from importlib import resources

    text = (resources.files("taskverify.tasks") / "insertion.toml").read_text()
    assert old in text
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_a_spec_whose_hole_leaves_no_wall_is_refused_by_validate_and_record(tmp_path, capsys):
    spec = _spec_variant(tmp_path, "size = [0.12, 0.12, 0.05]", "size = [0.032, 0.032, 0.05]")
    refused(capsys, tmp_path, "validate", spec, names="variant.toml", says="leaves no wall")
    refused(
        capsys, tmp_path, "record", tmp_path / "ws", "--task", spec, names="instances[0].target"
    )
    assert not (tmp_path / "ws").exists()


def test_a_spec_camera_at_its_own_look_at_point_is_refused(tmp_path, capsys):
    spec = _spec_variant(tmp_path, "look_at = [0.60, 0.0, 0.05]", "look_at = [0.10, -0.35, 0.50]")
    refused(capsys, tmp_path, "validate", spec, names="cameras[0].look_at")


def test_backgrounds_for_a_condition_that_ignores_them_are_refused(tmp_path, capsys):
    bg = tmp_path / "bg"
    write_image(bg / "cloth.png", np.full((32, 32, 3), 90, np.uint8))
    for condition in ("same", "camera"):
        refused(
            capsys, tmp_path, "record", tmp_path / "ws", "--task", "insertion",
            "--condition", condition, "--backgrounds", bg, names="--backgrounds",
        )  # fmt: skip
    assert not (tmp_path / "ws").exists()


# ------------------------------------------------------------------------------ guide
@pytest.mark.parametrize(
    "setting", ["guide.max_step_m=-1", "guide.dk=0", "guide.object_source='nose'"]
)
def test_guide_with_a_bad_loop_setting_keeps_the_finished_trials(built, tmp_path, capsys, setting):
    ws = _workspace(built, tmp_path)
    shutil.copytree(built / "model", ws / "models")
    trials = ws / "guidance" / "insertion" / "same.jsonl"
    trials.parent.mkdir(parents=True)
    trials.write_text('{"trial": 0, "mode": "closed", "config_hash": "x"}\n')
    refused(
        capsys, ws, "guide", ws, "--set", setting, "--trials", "1", "--task", "insertion",
        "--condition", "same", names=setting.split("=")[0],
    )  # fmt: skip


# ------------------------------------------------------------------------------ validate
@pytest.mark.parametrize(
    "what", ["truncated_manifest", "wrong_size_frame", "missing_frame", "coco"]
)
def test_validate_reads_a_workspace_as_deeply_as_the_stages(built, tmp_path, capsys, what):
    ws = _workspace(built, tmp_path)
    ep = ws / "recordings" / "insertion" / "eval" / "ep-00"
    doc = json.loads((ep / "episode.json").read_text())
    frame = ep / doc["frames"][1]["images"]["side"]
    if what == "truncated_manifest":
        (ep / "episode.json").write_text(json.dumps(doc)[:-40])
        names = "episode.json"
    elif what == "wrong_size_frame":
        write_image(frame, np.zeros((H + 2, W, 3), np.uint8))
        names = frame.name
    elif what == "missing_frame":
        frame.unlink()
        names = frame.name
    else:
        (ws / "synth").mkdir()
        (ws / "synth" / "annotations.json").write_text('{"images": [')
        names = "annotations.json"
    refused(capsys, ws, "validate", ws, names=names)


def test_validate_passes_a_sound_workspace_and_counts_an_unfinished_episode(
    built, tmp_path, capsys
):
    ws = _workspace(built, tmp_path)
    (ws / "recordings" / "insertion" / "eval" / "ep-01" / "base").mkdir(parents=True)
    rc = main(["validate", str(ws)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "2 episodes, 4 frames" in out and "1 unfinished" in out


@pytest.mark.parametrize(
    "verb, setting",
    [
        ("train", "status.success_threshold=5"),
        ("train", "train.threads=99999999999999999999"),
        ("record", "record.image_format='.gif'"),
        ("synth", "synth.image_format='jpg'"),
        ("guide", "guide.max_step_m=-1"),
    ],
)
def test_a_setting_out_of_range_is_refused_before_anything_is_written(
    built, tmp_path, capsys, verb, setting
):
    ws = _workspace(built, tmp_path)
    shutil.copytree(built / "model", ws / "models")  # a model from an earlier run
    extra = ["--task", "insertion"] if verb == "record" else []
    refused(capsys, ws, verb, ws, *extra, "--set", setting, names=setting.split("=")[0])


def test_record_says_its_size_first_and_refuses_more_than_the_free_disk(
    tmp_path, capsys, monkeypatch
):
    import shutil as sh
    from collections import namedtuple

    from taskverify.world import record as rec

    spec = tmp_path / "one.toml"
    text = (Path(rec.__file__).parents[1] / "tasks" / "toolbox.toml").read_text()
    head, first, *_ = text.split("[[instances]]")
    spec.write_text(head + "[[instances]]" + first)
    small = ["--set", "record.demo_frames=2", "--set", "record.success_captures=1"]
    small += ["--set", "record.eval_frames=2", "--set", "record.background_episodes=0"]
    small += ["--set", "record.workers=1", "--episodes", "0"]
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(sh, "disk_usage", lambda p: usage(10**6, 10**6 - 1000, 1000))
    rc, err = run(capsys, "record", tmp_path / "ws", "--task", spec, *small)
    assert rc == 2 and "MB are free" in err
    assert not (tmp_path / "ws" / "recordings" / "toolbox" / "demo").exists()
    monkeypatch.undo()
    assert main(["record", str(tmp_path / "ws"), "--task", str(spec), *small]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("record toolbox (same):") and "frames of 2 cameras" in out[0]


def test_a_file_the_system_refuses_ends_in_one_line_naming_it(tmp_path, capsys, monkeypatch):
    import errno

    from taskverify.cli import validate

    def full(path):
        raise OSError(errno.EFBIG, "File too large", str(tmp_path / "big.json"))

    rc, err = run(capsys, "validate", "x" * 300 + ".toml")  # a name the system refuses
    assert rc == 2 and "File name too long" in err and err.count("\n") == 0
    monkeypatch.setattr(validate, "validate_path", full)  # a disk that refuses a write
    rc, err = run(capsys, "validate", tmp_path)
    assert rc == 2 and err.count("\n") == 0
    assert "big.json: File too large" in err and "Traceback" not in err


# ------------------------------------------------------------------------------ assess streams
def test_assess_streams_every_frame_of_each_camera_once_loaded(built, tmp_path, capsys):
    rng = np.random.default_rng(3)
    for cam in ("base", "side"):
        for i in range(3):
            write_image(tmp_path / cam / f"{i:03d}.png", rng.integers(0, 255, (H, W, 3), np.uint8))
    out = tmp_path / "status.jsonl"
    argv = ["assess", str(built / "model"), "--camera", f"base={tmp_path / 'base'}"]
    argv += ["--camera", f"side={tmp_path / 'side'}", "--out", str(out)]
    assert main([*argv, "--overlay", str(tmp_path / "drawn")]) == 0
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert [d["frame"] for d in lines] == [0, 1, 2]
    assert lines[1]["images"]["side"].endswith("001.png")
    assert all(d["status"] in ("success", "in_progress", "unknown") for d in lines)
    assert sorted(p.name for p in (tmp_path / "drawn").iterdir()) == [
        "000000.png",
        "000001.png",
        "000002.png",
    ]
    capsys.readouterr()
    (tmp_path / "side" / "002.png").unlink()
    refused(capsys, tmp_path, *argv, names="base", says="different numbers of frames")
    refused(
        capsys, tmp_path, "assess", built / "model", f"base={tmp_path / 'base' / '000.png'}",
        "--camera", f"base={tmp_path / 'base'}", names="000.png", says="not both",
    )  # fmt: skip
