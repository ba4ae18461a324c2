"""Recording throughput: frames per second with one process and with two.

Records the same small workload (every instance of one task, a few frames per episode)
into fresh temporary workspaces with ``workers=1`` and ``workers=2`` and prints frames per
second, the speed-up, and where one frame's time goes (rendering both cameras, the sensor
model, ground truth, writing). A frame is one image from every camera (two here) plus
masks and truth. Timings on a shared machine vary; the ratio is measured in the same run.

Run: ``python benchmarks/bench_record.py [--task insertion] [--frames 10]`` (a script, not a
test; about a minute).
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from taskverify.config import RecordConfig
from taskverify.dataset import EpisodeWriter
from taskverify.tasks import load_task
from taskverify.world.record import record_task
from taskverify.world.sim import PyBulletWorld


def breakdown(spec, repeats: int = 10) -> dict[str, float]:
    """Seconds per frame spent in each step, measured on one scene."""
    from taskverify.world.sensor import apply_sensor

    out = {}
    with PyBulletWorld(spec, sensor_noise=False) as w, tempfile.TemporaryDirectory() as tmp:
        w.reset(spec.instances[0].name, seed=0)
        w.observe()
        cams = w.render_cameras
        t = time.perf_counter()
        for _ in range(repeats):
            raw = {n: w.renderer.raw(c) for n, c in cams.items()}
        out["render (both cameras)"] = (time.perf_counter() - t) / repeats
        rng = np.random.default_rng(0)
        t = time.perf_counter()
        for _ in range(repeats):
            imgs = {n: apply_sensor(r[0], w.renderer.sensor_styles[n], rng) for n, r in raw.items()}
        out["sensor model"] = (time.perf_counter() - t) / repeats
        t = time.perf_counter()
        for _ in range(repeats):
            obs = w.observe()
        out["observe (render + truth)"] = (time.perf_counter() - t) / repeats
        writer = EpisodeWriter(
            tmp,
            task=spec.name,
            instance="x",
            split="learned",
            kind="eval",
            cameras=list(cams),
            image_ext=".jpg",
        )
        t = time.perf_counter()
        for _ in range(repeats):
            writer.add_frame(0.0, imgs, obs.masks, obs.truth)
        out["write (jpg + png masks)"] = (time.perf_counter() - t) / repeats
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="insertion")
    ap.add_argument("--frames", type=int, default=10, help="frames per episode")
    args = ap.parse_args()
    spec = load_task(args.task)
    n = args.frames
    cfg = RecordConfig(demo_frames=n, success_captures=n, eval_frames=n)
    print(
        f"# recording throughput: task {spec.name}, {len(spec.instances)} instances, "
        f"{n} frames per episode, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs"
    )
    load = os.getloadavg()[0]
    results = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            cpu = time.process_time()
            s = record_task(tmp, spec, cfg, seed=0, workers=workers, progress=False)
            cpu = time.process_time() - cpu
            results[workers] = s
            extra = ""
            if workers == 1:  # recorded in this process: its CPU time is the work itself
                extra = (
                    f", {1e3 * cpu / s.frames:.0f} ms CPU/frame "
                    f"(= {s.frames / cpu:.2f} frames/s per free core)"
                )
            print(
                f"workers={workers}: {s.frames} frames ({s.recorded} episodes) in "
                f"{s.seconds:.1f} s = {s.frames_per_second:.2f} frames/s, "
                f"{s.bytes / max(s.frames, 1) / 1e3:.0f} kB/frame{extra}"
            )
    ratio = results[2].frames_per_second / max(results[1].frames_per_second, 1e-9)
    print(
        f"speed-up 2 vs 1 process: {ratio:.2f}x (load average before: {load:.1f} on "
        f"{os.cpu_count()} CPUs)"
    )
    print("# one frame, single process:")
    for k, v in breakdown(spec).items():
        print(f"  {k:28s} {1e3 * v:7.1f} ms")


if __name__ == "__main__":
    main()
