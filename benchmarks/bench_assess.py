"""Assessment speed: frames per second of the status estimator's networks, vs torchvision.

For one 400 x 320 frame and for a pair (the two cameras of one assessment), times

* ours: the quick-profile detector (:func:`taskverify.models.detect`) plus the pose
  regressor on the two best detections per frame (:func:`taskverify.models.predict_poses`),
  i.e. the network work of :meth:`TaskStatusEstimator.assess`;
* baseline: torchvision's ``fasterrcnn_mobilenet_v3_large_320_fpn(weights=None,
  weights_backbone=None)`` (its smallest Faster R-CNN), detection only, same frames,
  same process, same thread count.

With ``--model DIR`` (a model folder from ``taskverify train``) and ``--workspace WS`` the
trained networks run on that workspace's evaluation frames; otherwise freshly initialised
networks of the quick profile run on procedural frames. The inference cost does not depend
on the weights: the detector always scores a fixed number of proposals
(``train.detector_test_post_nms``) and the regressor sees at most two boxes per frame.

Run: ``python benchmarks/bench_assess.py [--repeats N] [--threads T] [--model DIR --workspace WS]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from taskverify.config import Config
from taskverify.models import detect, predict_poses
from taskverify.models.detector import build_detector
from taskverify.models.regressor import build_regressor
from taskverify.synth.backgrounds import procedural_background
from taskverify.tasks import BUILTIN_TASKS, category_names, load_task


def frames_from(workspace: str | None, n: int) -> list[np.ndarray]:
    if workspace:
        from taskverify.dataset import Workspace, find_episodes

        ws = Workspace(workspace)
        eps = find_episodes(ws.episodes_dir(BUILTIN_TASKS[0], "eval"))
        return [img for ep in eps for img in ep.images(0).values()][:n]
    rng = np.random.default_rng(0)
    return [procedural_background(rng, 400, 320) for _ in range(n)]


def per_call(fn, batch: list, repeats: int) -> float:
    """Seconds per call of ``fn(batch)`` (median of ``repeats`` after two warm-ups)."""
    for _ in range(2):
        fn(batch)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(batch)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--model", default=None, help="a trained model folder")
    ap.add_argument("--workspace", default=None, help="workspace whose eval frames to use")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = Config.profile("quick").train
    specs = [load_task(t) for t in BUILTIN_TASKS]
    names = category_names(specs)
    if args.model:
        from taskverify.models import load_detector, load_regressor

        det = load_detector(Path(args.model) / "detector", names)
        reg = load_regressor(Path(args.model) / "regressor", names)
    else:
        from taskverify.models import class_symmetry_orders

        torch.manual_seed(0)
        det = build_detector(names, cfg).to(memory_format=torch.channels_last).eval()
        reg = build_regressor(names, class_symmetry_orders(specs), cfg).eval()
    from torchvision.models.detection import fasterrcnn_mobilenet_v3_large_320_fpn

    base = fasterrcnn_mobilenet_v3_large_320_fpn(
        weights=None, weights_backbone=None, num_classes=len(names) + 1
    ).eval()
    frames = frames_from(args.workspace, 2)

    def ours(batch):
        for img, dets in zip(batch, detect(det, batch, 0.0), strict=True):
            top = dets[:2]
            if top:
                boxes = np.stack([d["box"] for d in top])
                predict_poses(reg, img, boxes, [d["class_name"] for d in top])

    def baseline(batch):
        with torch.no_grad():
            base([torch.from_numpy(im).permute(2, 0, 1).float() / 255 for im in batch])

    print(
        f"# {platform.processor() or platform.machine()}, torch {torch.__version__}, "
        f"{args.threads} threads, {'trained' if args.model else 'untrained'} networks"
    )
    results = {}
    for label, batch in (("one frame", frames[:1]), ("frame pair", frames[:2])):
        t_ours = per_call(ours, batch, args.repeats)
        t_base = per_call(baseline, batch, args.repeats)
        results[label] = {"ours_fps": 1 / t_ours, "baseline_fps": 1 / t_base}
        print(
            f"{label:10s}: ours {1 / t_ours:6.1f} /s ({t_ours * 1e3:6.1f} ms), "
            f"mobilenet_v3 FPN {1 / t_base:6.1f} /s ({t_base * 1e3:6.1f} ms), "
            f"ratio {t_base / t_ours:4.1f}x"
        )
    print(json.dumps(results))


if __name__ == "__main__":
    main()
