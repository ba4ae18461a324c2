"""Synthesis throughput: images per second, encoding and writing included.

Run: ``.venv/bin/python benchmarks/bench_synth.py [WORKSPACE]``. With a workspace that has
extraction outputs it composes from them; otherwise from the toy sources. The baseline,
measured in the same run, is the cost of the background and JPEG encoding alone (what any
generator pays), so the ratio shows what compositing and labelling add; the two-process run
is compared with one process writing the same way (its scaling), its start-up (worker
processes importing albumentations, which imports torch, and receiving the generator)
printed apart.
"""

from __future__ import annotations

import sys
import tempfile
import time

import cv2
import numpy as np

from taskverify.config import SynthConfig
from taskverify.dataset import Workspace
from taskverify.synth import SynthGenerator, build_generator, generate_dataset
from taskverify.synth.toy import toy_sources
from taskverify.tasks import BUILTIN_TASKS, category_names, load_task


def main() -> None:
    if len(sys.argv) > 1:
        ws = Workspace(sys.argv[1])
        gen = build_generator(ws, [load_task(t) for t in BUILTIN_TASKS], SynthConfig(), 0)
        what = f"workspace {sys.argv[1]}"
    else:
        srcs = [toy_sources(t, i) for i, t in enumerate(BUILTIN_TASKS)]
        gen = SynthGenerator(srcs, category_names([s.spec for s in srcs]), SynthConfig())
        what = "toy sources"
    n = 1500  # the quick profile's count
    for i in range(gen.N_CLOTHS * 2):  # warm the cloth pool, as a long run would be
        gen.sample(10_000 + i)
    t0 = time.perf_counter()
    for i in range(n // 4):
        img = gen._background(np.random.default_rng(i))
        cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 92])
    base = (n // 4) / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    for i in range(n // 4):
        s = gen.sample(i)
        cv2.imencode(".jpg", s.image, [cv2.IMWRITE_JPEG_QUALITY, 92])
    one = (n // 4) / (time.perf_counter() - t0)
    with tempfile.TemporaryDirectory() as d:
        stats = generate_dataset(gen, d, n, workers=2)
    with tempfile.TemporaryDirectory() as d:
        one_proc = generate_dataset(gen, d, n // 4, workers=1)
    print(f"synthesis from {what}, 400 x 320 JPEG")
    print(f"  baseline (background + encode only), 1 process: {base:8.1f} images/s")
    print(
        f"  full sample + encode, 1 process:               {one:8.1f} images/s "
        f"({one / base:.2f}x baseline)"
    )
    print(
        f"  generate_dataset, 1 process, {n // 4} images written: "
        f"{one_proc['steady_images_per_s']:8.1f} images/s"
    )
    print(
        f"  generate_dataset, 2 processes, {n} images written: "
        f"{stats['steady_images_per_s']:8.1f} images/s steady "
        f"({stats['steady_images_per_s'] / one_proc['steady_images_per_s']:.2f}x one process); "
        f"{stats['images_per_s']:.1f} images/s with the {stats['startup_s']:.1f} s start-up"
    )


if __name__ == "__main__":
    main()
