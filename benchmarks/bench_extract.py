"""Time the extraction's tracking: camera-frames per second, object and target together.

Tracks every demonstration of a recording (``DIR/recordings/<task>/demo``; default: a
synthetic two-camera recording made on the spot, ``tests/extraction/synthetic.py``) and
prints, per task, the rate of the particle-filter tracker (features, target, object; the
target's edges explained away) beside the rate of a baseline that runs the global search
(:func:`estimate_pose`, what detection without tracking costs) on every frame, measured in
the same run on the same frames. The acceptance bar is 5 camera-frames per second.

Run: ``python benchmarks/bench_extract.py [DIR] [--task NAME] [--frames N]``. Wall-clock
rates on a shared machine swing with its load; CPU seconds (process time) are shown too.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from taskverify.config import Config
from taskverify.dataset import Workspace, find_episodes
from taskverify.extraction import compute_features, estimate_pose, learn_model
from taskverify.extraction.demos import PartsTracker
from taskverify.extraction.labels import label_masks
from taskverify.extraction.settings import feature_params, model_params, search_params
from taskverify.tasks import load_task


def _clock():
    return time.perf_counter(), time.process_time()


def bench_episode(ep, order: int, cfg, frames: int | None, baseline: bool) -> dict:
    """Track (and, with ``baseline``, globally search) one episode in each camera."""
    fp, mp, sp = feature_params(cfg), model_params(cfg), search_params(cfg)
    out = {"frames": 0, "track_wall": 0.0, "track_cpu": 0.0, "base_wall": 0.0, "base_cpu": 0.0}
    n = len(ep) if frames is None else min(frames, len(ep))
    for cam in ep.cameras:
        rng = np.random.default_rng(0)
        images = [ep.image(i, cam) for i in range(n)]
        masks = label_masks(ep, cam, 0)
        f0 = compute_features(images[0], fp)
        models = {
            r: learn_model(images[0], masks[r], order, mp, fp, rng, features=f0)
            for r in ("object", "target")
        }
        tracker = PartsTracker(models, cfg, rng)
        w0, c0 = _clock()
        for i, img in enumerate(images):
            tracker.update(compute_features(img, fp), explain=i > 0)
        w1, c1 = _clock()
        out["frames"] += n
        out["track_wall"] += w1 - w0
        out["track_cpu"] += c1 - c0
        if baseline:
            w0, c0 = _clock()
            for img in images:
                f = compute_features(img, fp)
                for m in models.values():
                    estimate_pose(m, f, sp, rng, cfg.lost_score)
            w1, c1 = _clock()
            out["base_wall"] += w1 - w0
            out["base_cpu"] += c1 - c0
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", nargs="?", help="workspace with recordings (default: synthetic)")
    ap.add_argument("--task", help="only this task")
    ap.add_argument("--frames", type=int, default=None, help="at most N frames per episode")
    ap.add_argument("--no-baseline", action="store_true", help="skip the global-search rate")
    args = ap.parse_args(argv)
    cfg = Config.profile("quick").extract
    tmp = None
    if args.dir is None:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from tests.extraction.synthetic import make_recording

        tmp = tempfile.TemporaryDirectory()
        make_recording(tmp.name, frames=30, success=0)
        root = Path(tmp.name)
    else:
        root = Path(args.dir)
    ws = Workspace(root)
    tasks = (
        [args.task]
        if args.task
        else sorted(p.name for p in (root / "recordings").iterdir() if (p / "demo").is_dir())
    )
    print(
        f"{'task':<12} {'camera-frames':>13} {'track fps':>10} {'(cpu)':>7} "
        f"{'search fps':>11} {'(cpu)':>7} {'speed-up':>9}"
    )
    for task in tasks:
        order = load_task(task).symmetry_order
        tot = {
            "frames": 0,
            "track_wall": 0.0,
            "track_cpu": 0.0,
            "base_wall": 0.0,
            "base_cpu": 0.0,
        }
        for ep in find_episodes(ws.episodes_dir(task, "demo")):
            r = bench_episode(ep, order, cfg, args.frames, not args.no_baseline)
            for k in tot:
                tot[k] += r[k]
        fr = tot["frames"]
        tw, tc = fr / tot["track_wall"], fr / max(tot["track_cpu"], 1e-9)
        if args.no_baseline:
            print(f"{task:<12} {fr:>13} {tw:>10.1f} {tc:>7.1f}")
        else:
            bw, bc = fr / tot["base_wall"], fr / max(tot["base_cpu"], 1e-9)
            print(
                f"{task:<12} {fr:>13} {tw:>10.1f} {tc:>7.1f} {bw:>11.1f} {bc:>7.1f} "
                f"{tw / bw:>8.1f}x"
            )
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
