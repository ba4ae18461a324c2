"""Small valid artefacts made without training or rendering, for the tests that feed
taskverify bad input: untrained detector and regressor checkpoints and a model folder
around them, and a tiny hand-made episode."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from taskverify.config import TrainConfig
from taskverify.dataset import EpisodeWriter, Workspace, write_cameras
from taskverify.geometry import PinholeCamera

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
W, H = 40, 32
CAMS = {
    "base": PinholeCamera.look_at("base", [1.0, -0.3, 0.6], [0.6, 0, 0.05], width=W, height=H),
    "side": PinholeCamera.look_at("side", [0.7, 0.6, 0.5], [0.6, 0, 0.05], width=W, height=H),
}


def write_untrained_model(
    root: Path, tasks=("insertion",), train: TrainConfig = TINY_TRAIN, cams=None, seed: int = 0
) -> list[str]:
    """A model folder (estimator.json, checkpoints, specs, cameras (default 40 x 32), ProMPs)
    for ``tasks`` with untrained networks shaped by ``train``; returns its class names."""
    import torch

    from taskverify.models import build_detector, build_regressor, class_symmetry_orders
    from taskverify.models.bundle import write_bundle
    from taskverify.models.checkpoint import architecture, save_checkpoint
    from taskverify.motion import ProMP
    from taskverify.tasks import category_names, load_task

    torch.manual_seed(seed)
    cams = cams or CAMS
    specs = [load_task(t) for t in tasks]
    names = category_names(specs)
    orders = class_symmetry_orders(specs)
    common = {"class_names": names, "step": 0, "iterations": 0, "complete": True}
    save_checkpoint(
        root / "detector",
        "detector",
        build_detector(names, train),
        common | {"architecture": architecture("detector", train)},
    )
    save_checkpoint(
        root / "regressor",
        "regressor",
        build_regressor(names, orders, train),
        common | {"architecture": architecture("regressor", train), "symmetry_orders": orders},
    )
    t = np.linspace(0, 1, 20)[:, None]
    trajs = [np.hstack([t, t, 1 - t]) * 0.05 + 0.01 * i for i in range(3)]
    promps = {s.name: ProMP(3, n_basis=5).fit(trajs) for s in specs}
    write_bundle(root, specs, {s.name: cams for s in specs}, promps, names, 0.7, 0.5)
    return names


def write_tiny_episode(ws_root: Path, task: str = "insertion", kind: str = "demo") -> Path:
    """A workspace with a two-frame episode of two 40 x 32 cameras (masks, ground truth);
    returns the episode folder."""
    rng = np.random.default_rng(0)
    Workspace(ws_root).create(seed=0)
    write_cameras(ws_root / "recordings" / task / "cameras.json", CAMS)
    folder = ws_root / "recordings" / task / kind / "ep-00"
    with EpisodeWriter(
        folder,
        task=task,
        instance="red_square_peg",
        split="learned",
        kind=kind,
        cameras=list(CAMS),
        mask_labels={"object": 1, "target": 2},
    ) as w:
        for t in range(2):
            imgs = {c: rng.integers(0, 255, (H, W, 3), dtype=np.uint8) for c in CAMS}
            masks = {c: rng.integers(0, 3, (H, W), dtype=np.uint8) for c in CAMS}
            w.add_frame(0.1 * t, imgs, masks, {"success": False, "phase": 0.5 * t})
    return folder
