"""Valid base files the fuzz targets damage, made once per session, and the count of the
inputs each target tried (printed at the end: ``fuzz inputs tried``)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from taskverify.config import TrainConfig
from taskverify.dataset import EpisodeWriter, Workspace, write_cameras
from taskverify.geometry import PinholeCamera

from .counts import TRIED

TINY_TRAIN = TrainConfig(
    detector_min_size=32,
    detector_max_size=40,
    detector_head_dim=16,
    detector_rpn_pre_nms=50,
    detector_rpn_post_nms=20,
    regressor_crop=32,
    regressor_head_dim=16,
    threads=1,
    device="cpu",
)
CAMS = {
    "base": PinholeCamera.look_at("base", [1.0, -0.3, 0.6], [0.6, 0, 0.05], width=40, height=32),
    "side": PinholeCamera.look_at("side", [0.7, 0.6, 0.5], [0.6, 0, 0.05], width=40, height=32),
}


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
    rng = np.random.default_rng(0)
    folder = base_dir / "ws" / "recordings" / "insertion" / "demo" / "ep-00"
    Workspace(base_dir / "ws").create(seed=0)
    write_cameras(base_dir / "ws" / "recordings" / "insertion" / "cameras.json", CAMS)
    with EpisodeWriter(
        folder,
        task="insertion",
        instance="red_square_peg",
        split="learned",
        kind="demo",
        cameras=["base", "side"],
        mask_labels={"object": 1, "target": 2},
    ) as w:
        for t in range(2):
            imgs = {c: rng.integers(0, 255, (32, 40, 3), dtype=np.uint8) for c in CAMS}
            masks = {c: rng.integers(0, 3, (32, 40), dtype=np.uint8) for c in CAMS}
            truth = {"success": False, "phase": 0.5 * t}
            w.add_frame(0.1 * t, imgs, masks, truth)
    return folder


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
    import torch

    from taskverify.models import build_detector, build_regressor, class_symmetry_orders
    from taskverify.models.checkpoint import architecture, save_checkpoint
    from taskverify.motion import ProMP
    from taskverify.status.bundle import write_bundle
    from taskverify.tasks import category_names, load_task

    torch.manual_seed(0)
    spec = load_task("insertion")
    names = category_names([spec])
    orders = class_symmetry_orders([spec])
    root = base_dir / "model"
    det = build_detector(names, TINY_TRAIN)
    reg = build_regressor(names, orders, TINY_TRAIN)
    common = {"class_names": names, "step": 0, "iterations": 0, "complete": True}
    save_checkpoint(
        root / "detector",
        "detector",
        det,
        common | {"architecture": architecture("detector", TINY_TRAIN)},
    )
    save_checkpoint(
        root / "regressor",
        "regressor",
        reg,
        common | {"architecture": architecture("regressor", TINY_TRAIN), "symmetry_orders": orders},
    )
    t = np.linspace(0, 1, 20)[:, None]
    promp = ProMP(3, n_basis=5).fit([np.hstack([t, t, 1 - t]) * 0.05 + 0.01 * i for i in range(3)])
    write_bundle(root, [spec], {"insertion": CAMS}, {"insertion": promp}, names, 0.7, 0.5)
    return root, names


@pytest.fixture
def scratch(tmp_path_factory) -> Path:
    """A folder the target may overwrite on every example (one per test)."""
    d = tmp_path_factory.mktemp("fuzz")
    yield d
    shutil.rmtree(d, ignore_errors=True)
