"""A procedural toy task source (bars on blocks), for tests, benchmarks and examples.

It stands in for real extraction outputs where none exist, e.g. to measure the generator's
throughput or check its labels against its pixels. It is never used by the pipeline.
"""

from __future__ import annotations

import numpy as np

from taskverify.synth.compose import Cutout
from taskverify.synth.sources import PoseTrack, TaskSources
from taskverify.tasks import load_task


def bar_cutout(
    length: int, width: int, color, role: str, instance: str = "toy", task: str = "insertion"
) -> Cutout:
    """A horizontal bar with a darker stripe (theta 0), centre at its mask centroid."""
    rgba = np.zeros((width + 4, length + 4, 4), np.uint8)
    rgba[2:-2, 2:-2, :3] = color
    rgba[2:-2, 2 + length // 3 : 4 + length // 3, :3] = np.asarray(color) // 2
    rgba[2:-2, 2:-2, 3] = 255
    ys, xs = np.nonzero(rgba[..., 3])
    return Cutout(rgba, (float(xs.mean()), float(ys.mean())), 0.0, task, instance, role, "base")


def toy_sources(task: str = "insertion", seed: int = 0, n: int = 40) -> TaskSources:
    """Sources of one built-in task's classes with toy cut-outs and a straight-line track."""
    rng = np.random.default_rng(seed)
    spec = load_task(task)
    inst = spec.instances_in("learned")[0].name
    k = np.linspace(0, 1, n)
    obj = np.stack([120 + 80 * k, 60 + 120 * k, -1.2 + 0.8 * k, np.ones(n), k], 1)
    tgt = np.tile([200.0, 200.0, 0.2, 1.0], (n, 1)) + rng.normal(0, 0.3, (n, 4)) * [1, 1, 0, 0]
    src = TaskSources(spec=spec, cameras=["base"])
    src.tracks["base"] = PoseTrack(obj, tgt)
    src.cutouts[("object", "base")] = [bar_cutout(60, 14, (200, 40, 30), "object", inst, task)]
    src.cutouts[("target", "base")] = [bar_cutout(70, 40, (90, 110, 150), "target", inst, task)]
    src.cutouts[("success", "base")] = [bar_cutout(72, 46, (150, 80, 90), "success", inst, task)]
    src.success_poses["base"] = np.array([[200.0, 195.0, 0.2]])
    return src
