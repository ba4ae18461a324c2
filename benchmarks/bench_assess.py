"""Assessment speed: frames per second of the status estimator, vs torchvision's detector.

For one 400 x 320 frame and for a pair (the two cameras of one assessment), times

* ``assess``: :meth:`TaskStatusEstimator.assess` end to end (detector, pose regressor on
  the object and target boxes, triangulation, phase), with the PyTorch backend and with the
  onnxruntime backend (the graphs of ``taskverify export MODEL_DIR --onnx``);
* ``networks``: the frames' tensors, the detector and one regressor call on the two best
  detections of every frame, without the estimator's bookkeeping, each backend;
* baseline: torchvision's ``fasterrcnn_mobilenet_v3_large_320_fpn(weights=None,
  weights_backbone=None)`` (its smallest Faster R-CNN), detection only, same frames,
  same process, same thread count.

The model folder (``--model``, default ``runs/demo/models`` of ``make demo``) is exported to
ONNX first if it has no current export. Frames are the insertion task's evaluation frames of
``--workspace`` (default: the model folder's workspace), else procedural ones. The cost does
not depend on what the frames show: the detector always scores a fixed number of proposals
(``train.detector_test_post_nms``) and the regressor sees at most two boxes per frame.

With ``--mirror-ab`` it also times the PyTorch regressor on the two best detections of
each frame with its mirror averaging (``train.regressor_mirror_average``) on and off,
alternating in this process on the same frames and boxes.

Run: ``python benchmarks/bench_assess.py [--repeats N] [--threads T] [--model DIR]
[--workspace WS] [--mirror-ab]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from taskverify.models.deploy import export_onnx, has_current_export
from taskverify.status import TaskStatusEstimator
from taskverify.synth.backgrounds import procedural_background
from taskverify.tasks import BUILTIN_TASKS


def frames_from(workspace: Path | None, n: int) -> list[np.ndarray]:
    if workspace is not None and (workspace / "workspace.json").is_file():
        from taskverify.dataset import Workspace, find_episodes

        ws = Workspace(workspace)
        eps = find_episodes(ws.episodes_dir(BUILTIN_TASKS[0], "eval"))
        found = [img for ep in eps[:1] for img in ep.images(len(ep) // 2).values()][:n]
        if len(found) == n:
            return found
    rng = np.random.default_rng(0)
    return [procedural_background(rng, 400, 320) for _ in range(n)]


def per_call(fn, batch, repeats: int) -> float:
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
    ap.add_argument("--model", type=Path, default=Path("runs/demo/models"))
    ap.add_argument("--workspace", type=Path, default=None)
    ap.add_argument("--mirror-ab", action="store_true", help="regressor with / without mirror")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if not (args.model / "estimator.json").is_file():
        raise SystemExit(f"{args.model}: no model folder (train one: make demo)")
    if not has_current_export(args.model):
        export_onnx(args.model)
    estimators = {b: TaskStatusEstimator.load(args.model, backend=b) for b in ("torch", "onnx")}
    names = estimators["torch"].class_names
    from torchvision.models.detection import fasterrcnn_mobilenet_v3_large_320_fpn

    base = fasterrcnn_mobilenet_v3_large_320_fpn(
        weights=None, weights_backbone=None, num_classes=len(names) + 1
    ).eval()
    frames = frames_from(args.workspace or args.model.parent, 2)
    cams = list(estimators["torch"].cameras[BUILTIN_TASKS[0]])

    def networks(est):
        def run(batch):
            tensors = est.prepare(batch)
            index, boxes, labels = top_boxes(est, est.detector(tensors))
            if len(boxes):
                est.regressor(tensors, index, boxes, labels)

        return run

    def assess(est):
        def run(batch):
            est.assess(dict(zip(cams, batch, strict=False)), task=BUILTIN_TASKS[0])

        return run

    def baseline(batch):
        with torch.no_grad():
            base([torch.from_numpy(im).permute(2, 0, 1).float() / 255 for im in batch])

    print(
        f"# {platform.processor() or platform.machine()}, torch {torch.__version__}, "
        f"{args.threads} threads, model {args.model}"
    )
    results = {}
    for label, batch in (("one frame", frames[:1]), ("frame pair", frames[:2])):
        t_base = per_call(baseline, batch, args.repeats)
        row = {"mobilenet_v3_fpn": 1 / t_base}
        print(f"{label}: mobilenet_v3 FPN {1 / t_base:6.1f} /s ({t_base * 1e3:6.1f} ms)")
        for what, make in (("assess", assess), ("networks", networks)):
            for backend, est in estimators.items():
                t = per_call(make(est), batch, args.repeats)
                row[f"{what}_{backend}"] = 1 / t
                print(
                    f"{label}: {what:8s} {backend:5s} {1 / t:6.1f} /s ({t * 1e3:6.1f} ms), "
                    f"{t_base / t:4.1f}x the baseline"
                )
        results[label] = row
    if args.mirror_ab:
        results["mirror_ab"] = mirror_ab(args, estimators["torch"], frames)
    print(json.dumps(results))


def top_boxes(est, detections) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame index (N,), boxes (N, 4) float32 and regressor labels (N,) of the two best
    detections of every frame (``detections``: the estimator's detector's, per frame)."""
    index, boxes, labels = [], [], []
    for i, dets in enumerate(detections):
        for d in dets[:2]:
            cls = f"{d.task}/{est.specs[d.task].classes[d.label]}"
            index.append(i)
            boxes.append(d.box)
            labels.append(est.class_names.index(cls) + 1)
    return (
        np.array(index, np.int64),
        np.array(boxes, np.float32).reshape(-1, 4),
        np.array(labels, np.int64),
    )


def mirror_ab(args, est, frames) -> dict[str, float]:
    """Seconds per frame pair of the PyTorch regressor with mirror averaging on and off."""
    from taskverify.models import load_regressor
    from taskverify.models.regressor import regress_frames

    reg = load_regressor(args.model / "regressor", est.class_names)
    tensors = est.prepare(frames)
    index, boxes, labels = top_boxes(est, est.detector(tensors))

    def run(_):
        regress_frames(reg, tensors, index, boxes, labels)

    times = {True: [], False: []}
    for _ in range(5):  # alternate, so a slow spell of this shared machine hits both
        for on in (True, False):
            reg.mirror_average = on
            times[on].append(per_call(run, None, args.repeats))
    on, off = (float(np.median(times[k])) for k in (True, False))
    print(
        f"regressor on {len(boxes)} boxes of {len(set(index.tolist()))} frames: mirror averaged "
        f"{on * 1e3:.2f} ms, plain {off * 1e3:.2f} ms ({on / off:.2f}x)"
    )
    return {"mirror_s": on, "plain_s": off, "boxes": len(boxes)}


if __name__ == "__main__":
    main()
