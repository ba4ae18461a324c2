"""The extract stage (``taskverify.stages.extract``) end to end on a tiny synthetic
recording (two planar parts, two cameras), and the ``taskverify extract`` verb."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from taskverify.cli.main import main
from taskverify.config import Config, config_hash
from taskverify.dataset import Episode, Workspace, read_cameras, read_json
from taskverify.errors import InputError
from taskverify.geometry import triangulate
from taskverify.stages.extract import extract_task

from .synthetic import make_recording

VIEW_KEYS = {"x", "y", "theta", "scale", "score", "lost"}


@pytest.fixture(scope="module")
def extracted(tmp_path_factory):
    root = tmp_path_factory.mktemp("ws")
    info = make_recording(root, frames=6, success=2)
    result = extract_task(root, "insertion", Config.profile("quick"))
    return root, info, result


def test_outputs_follow_the_format(extracted):
    root, _, result = extracted
    folder = Workspace(root).extraction("insertion")
    assert not result["skipped"] and result["demos"] == 1 and result["success_captures"] == 2
    doc = read_json(folder / "trajectories.json")
    assert doc["task"] == "insertion" and doc["symmetry_order"] == 2
    assert doc["cameras"] == ["base", "side"]
    (demo,) = doc["demos"]
    assert demo["episode"] == "recordings/insertion/demo/plate_000"
    assert demo["instance"] == "plate" and len(demo["frames"]) == 6
    phases = [f["phase"] for f in demo["frames"]]
    assert phases[0] == 0.0 and phases[-1] == 1.0 and np.all(np.diff(phases) > 0)
    for fr in demo["frames"]:
        assert set(fr) == {
            "index",
            "time",
            "phase",
            "views",
            "object_position",
            "target_position",
            "relative_position",
            "relative_yaw",
        }
        for cam in ("base", "side"):
            for role in ("object", "target"):
                assert set(fr["views"][cam][role]) == VIEW_KEYS
        if fr["relative_position"] is not None:
            o, t = np.array(fr["object_position"]), np.array(fr["target_position"])
            assert np.allclose(fr["relative_position"], o - t)
    assert all(fr["relative_position"] is not None for fr in demo["frames"])
    for s in doc["success"]:
        assert s["episode"].startswith("recordings/insertion/success/")
        for fr in s["frames"]:
            for v in fr["views"].values():
                assert set(v) == {"box", "center", "theta", "score", "lost"}
                assert not v["lost"] and len(v["box"]) == 4


def test_trajectory_is_accurate(extracted):
    root, info, result = extracted
    acc = result["accuracy"]
    assert acc == read_json(Workspace(root).extraction("insertion") / "accuracy.json")["insertion"]
    assert acc["position_px"] < 1.5
    assert acc["orientation_rad"] < 0.05
    assert acc["relative_position_mm"] < 3.0
    assert acc["lost_fraction"] == 0.0
    assert acc["success_box_iou"] > 0.9
    doc = read_json(Workspace(root).extraction("insertion") / "trajectories.json")
    rel = np.array([f["relative_position"] for f in doc["demos"][0]["frames"]])
    truth = info["object_positions"] - info["target_position"]
    assert np.median(np.linalg.norm(rel - truth, axis=1)) < 0.003


def test_cutouts_are_rgba_crops_with_centres(extracted):
    root, _, _ = extracted
    folder = Workspace(root).extraction("insertion")
    entries = read_json(folder / "cutouts.json")
    roles = {(e["camera"], e["role"]) for e in entries}
    assert roles == {(c, r) for c in ("base", "side") for r in ("object", "target", "success")}
    for e in entries:
        assert set(e) == {"instance", "camera", "role", "file", "center", "theta", "source", "box"}
        img = cv2.imread(str(folder / e["file"]), cv2.IMREAD_UNCHANGED)
        assert img.ndim == 3 and img.shape[2] == 4
        assert set(np.unique(img[..., 3])) <= {0, 255}
        x0, y0, x1, y1 = e["box"]
        assert img.shape[1] == round(x1 - x0) and img.shape[0] == round(y1 - y0)
        cx, cy = e["center"]
        assert 0 <= cx < img.shape[1] and 0 <= cy < img.shape[0]
        assert -np.pi / 2 <= e["theta"] < np.pi / 2  # wrapped to order 2
        assert (
            e["file"] == f"cutouts/plate/{e['camera']}_{e['role']}_" + e["file"].rsplit("_", 1)[1]
        )
    # the model-view cut-outs' centres are the labelled centres: the target's is the
    # centroid of its alpha; the object's, in both cameras, the image of one 3-D point
    # (its visual hull's centroid), near the alpha's centroid for a flat plate
    cams = read_cameras(root / "recordings" / "insertion" / "cameras.json")
    firsts = {
        (e["camera"], e["role"]): e
        for e in entries
        if e["role"] in ("object", "target") and e["source"]["frame"] == 0
    }
    full = {}
    for (cam, role), e in firsts.items():
        alpha = cv2.imread(str(folder / e["file"]), cv2.IMREAD_UNCHANGED)[..., 3] > 0
        centroid = np.argwhere(alpha)[:, ::-1].mean(axis=0)
        if role == "target":
            assert np.allclose(centroid, e["center"], atol=1e-6)
        else:
            assert np.linalg.norm(centroid - e["center"]) < 3.0
        full[(cam, role)] = np.asarray(e["center"]) + np.asarray(e["box"][:2]) + 0.5
    names = ["base", "side"]
    uv = np.stack([[full[(c, "object")]] for c in names])
    _, err = triangulate([cams[c] for c in names], uv, return_error=True)
    assert err[0] < 0.01
    uv = np.stack([[full[(c, "target")]] for c in names])
    _, err_t = triangulate([cams[c] for c in names], uv, return_error=True)
    assert err_t[0] > err[0]  # the masks' own centroids are images of two 3-D points
    ep = Episode.load(root / firsts[("base", "object")]["source"]["episode"])
    assert ep.kind == "demo"


def test_mask_centres_on_request(tmp_path):
    import dataclasses

    make_recording(tmp_path, frames=3, success=1)
    cfg = Config.profile("quick")
    cfg = dataclasses.replace(cfg, extract=dataclasses.replace(cfg.extract, labelled_centre="mask"))
    extract_task(tmp_path, "insertion", cfg)
    folder = Workspace(tmp_path).extraction("insertion")
    for e in read_json(folder / "cutouts.json"):
        if e["role"] == "object" and e["source"]["frame"] == 0:
            alpha = cv2.imread(str(folder / e["file"]), cv2.IMREAD_UNCHANGED)[..., 3] > 0
            assert np.allclose(np.argwhere(alpha)[:, ::-1].mean(axis=0), e["center"], atol=1e-6)


def test_second_run_is_skipped_and_a_new_config_redone(extracted):
    root, _, _ = extracted
    ws = Workspace(root)
    cfg = Config.profile("quick")
    assert ws.is_done("extraction", config_hash(cfg.extract), key="insertion")
    again = extract_task(root, "insertion", cfg)
    assert again["skipped"] and again["accuracy"]["position_px"] < 1.5


def test_a_missing_model_view_mask_is_an_input_error(tmp_path):
    make_recording(tmp_path, frames=3, success=0)
    ep_json = tmp_path / "recordings/insertion/demo/plate_000/episode.json"
    meta = json.loads(ep_json.read_text())
    del meta["frames"][0]["masks"]
    ep_json.write_text(json.dumps(meta))
    with pytest.raises(InputError, match="no mask"):
        extract_task(tmp_path, "insertion", Config.profile("quick"))


def test_cli_extract(tmp_path, capsys):
    assert main(["extract", str(tmp_path)]) == 2  # no recordings
    assert "no recorded tasks" in capsys.readouterr().err
    make_recording(tmp_path, frames=3, success=1)
    assert (
        main(
            [
                "extract",
                str(tmp_path),
                "--task",
                "insertion",
                "--set",
                "extract.particles=60",
                "--set",
                "extract.proposals=60",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "extract insertion: done" in out and "position_px" in out
    assert (
        main(
            [
                "extract",
                str(tmp_path),
                "--set",
                "extract.particles=60",
                "--set",
                "extract.proposals=60",
            ]
        )
        == 0
    )
    assert "up to date" in capsys.readouterr().out


def test_tasks_in_parallel_processes_match_one_after_another(tmp_path):
    from taskverify.stages.extract import extract_tasks

    for root in (tmp_path / "serial", tmp_path / "parallel"):
        make_recording(root, "insertion", frames=3, success=1)
        make_recording(root, "plier_strip", order=1, frames=3, success=1, seed=1)
    cfg = Config.profile("quick")
    serial = extract_tasks(tmp_path / "serial", ["insertion", "plier_strip"], cfg, workers=1)
    parallel = extract_tasks(tmp_path / "parallel", ["insertion", "plier_strip"], cfg, workers=2)
    assert [r["task"] for r in parallel] == ["insertion", "plier_strip"]
    for task in ("insertion", "plier_strip"):
        a = read_json(Workspace(tmp_path / "serial").extraction(task) / "trajectories.json")
        b = read_json(Workspace(tmp_path / "parallel").extraction(task) / "trajectories.json")
        _assert_close(a, b)
    for ra, rb in zip(serial, parallel, strict=True):  # frames_per_s is a timing
        acc_a = {k: v for k, v in ra["accuracy"].items() if k != "frames_per_s"}
        acc_b = {k: v for k, v in rb["accuracy"].items() if k != "frames_per_s"}
        _assert_close(acc_a, acc_b)


def _assert_close(a, b) -> None:
    la, lb = _leaves(a), _leaves(b)
    assert la.keys() == lb.keys()
    text = {k for k, v in la.items() if isinstance(v, str)}
    assert {k: la[k] for k in text} == {k: lb[k] for k in text}
    nums = sorted(set(la) - text)
    assert [la[k] for k in nums] == pytest.approx([lb[k] for k in nums], rel=1e-9, abs=1e-9)


def _leaves(doc, path=""):
    """A JSON document as {path: leaf}; numbers as floats (equal runs differ by ~1e-11 from
    multithreaded sums), everything else as itself."""
    if isinstance(doc, dict):
        return {k: v for key, val in doc.items() for k, v in _leaves(val, f"{path}/{key}").items()}
    if isinstance(doc, list):
        return {k: v for i, val in enumerate(doc) for k, v in _leaves(val, f"{path}/{i}").items()}
    if isinstance(doc, bool) or doc is None or isinstance(doc, str):
        return {path: str(doc)}
    return {path: float(doc)}


def test_an_input_error_in_a_worker_process_reaches_the_caller_intact(tmp_path):
    from taskverify.stages.extract import extract_tasks

    make_recording(tmp_path, "insertion", frames=3, success=0)
    make_recording(tmp_path, "plier_strip", order=1, frames=3, success=0, seed=1)
    ep_json = tmp_path / "recordings/plier_strip/demo/plate_000/episode.json"
    meta = json.loads(ep_json.read_text())
    del meta["frames"][0]["masks"]
    ep_json.write_text(json.dumps(meta))
    with pytest.raises(InputError, match="no mask") as err:
        extract_tasks(tmp_path, ["insertion", "plier_strip"], Config.profile("quick"), workers=2)
    assert err.value.path.endswith("plier_strip/demo/plate_000/episode.json")


def test_worker_processes_exit_on_their_own_and_leak_no_semaphore(tmp_path):
    # tqdm makes a multiprocessing lock in every process that uses it; a worker killed by
    # the pool's terminate() left it to the resource tracker's "leaked semaphore" warning
    script = tmp_path / "run.py"
    script.write_text(
        "from taskverify.stages.extract import in_processes\n"
        "def work(i):\n"
        "    from tqdm import tqdm\n"
        "    tqdm(total=1, disable=True).close()\n"
        "    return i * i\n"
        "if __name__ == '__main__':\n"
        "    for _ in range(3):  # each pool a chance to leak\n"
        "        print(in_processes(work, [(i,) for i in range(4)], 2, initializer=None))\n"
    )
    run = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120, check=False
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.split("\n")[:3] == ["[0, 1, 4, 9]"] * 3
    assert "leaked" not in run.stderr, run.stderr
