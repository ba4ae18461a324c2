"""Detection with the arm holding the object vs with the hand of the demonstrations.

The demonstrations show the object in a hand; in guided trials the robot's gripper holds it.
This script measures, with a trained model folder, the detector's recall of the object and
the target on both kinds of frames:

* arm: robot trials set up as ``taskverify guide`` does (``same`` condition, the trial
  seeds of the workspace's config), the gripper holding the object at phases 0, 0.3, 0.6,
  0.85 and 0.95 of the straight way from the trial's start to the goal;
* hand: every third frame of the task's held-out evaluation episodes.

A part counts when at least 30 % of it is visible; it is found when a detection of its
class scoring at least 0.3 overlaps its true visible box with IoU >= 0.5.

Run: ``python examples/arm_vs_hand.py WORKSPACE [--task insertion] [--trials 6]``.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from torchvision.ops import box_iou

from taskverify.config import Config
from taskverify.control.trials import trial_seed
from taskverify.dataset import Workspace, find_episodes
from taskverify.status import TaskStatusEstimator
from taskverify.tasks import load_task
from taskverify.types import Pose3D
from taskverify.world.scene import condition_instances
from taskverify.world.sim import PyBulletWorld
from taskverify.world.trial import setup_trial

PHASES = (0.0, 0.3, 0.6, 0.85, 0.95)


def found(estimator, spec, frames, views) -> dict[str, list[bool]]:
    """Per role, whether each visible part of one multi-camera frame was detected."""
    out: dict[str, list[bool]] = {"object": [], "target": []}
    cls = {r: f"{spec.name}/{c}" for r, c in spec.classes.items()}
    for cam, dets in zip(frames, estimator.detector(list(frames.values())), strict=True):
        for role in out:
            v = views[cam][role]
            if not v.get("visible") or v.get("box") is None or v.get("visible_fraction", 1) < 0.3:
                continue
            boxes = [d["box"] for d in dets if d["class_name"] == cls[role] and d["score"] >= 0.3]
            ious = box_iou(
                torch.tensor(np.array(boxes).reshape(-1, 4)), torch.tensor([v["box"]], dtype=float)
            )
            out[role].append(bool(ious.numel() and ious.max() >= 0.5))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("workspace")
    ap.add_argument("--task", default="insertion")
    ap.add_argument("--trials", type=int, default=6)
    args = ap.parse_args()
    ws = Workspace(args.workspace)
    spec = load_task(args.task)
    cfg = Config.profile("quick")
    estimator = TaskStatusEstimator.load(ws.models)
    tally = {k: {"object": [], "target": []} for k in ("arm", "hand")}
    with PyBulletWorld(spec, robot=True) as world:
        instances = condition_instances(spec, "same")
        for i in range(args.trials):
            seed = trial_seed(cfg.seed, spec.name, "same", i)
            name = instances[i % len(instances)].name
            scene = setup_trial(world, name, seed=seed, condition="same", cfg=cfg.guide)
            for k in PHASES:
                position = (1 - k) * scene.start.position + k * scene.goal.position
                position = position + np.array([0.0, 0.0, 0.03 if k > 0.9 else 0.0])
                world.robot.teleport(Pose3D(position, scene.goal.quaternion))
                obs = world.observe()
                for role, hits in found(estimator, spec, obs.images, obs.truth["views"]).items():
                    tally["arm"][role] += hits
    for ep in find_episodes(ws.episodes_dir(spec.name, "eval")):
        for f in range(0, len(ep), 3):
            for role, hits in found(estimator, spec, ep.images(f), ep.truth(f)["views"]).items():
                tally["hand"][role] += hits
    for kind, roles in tally.items():
        parts = ", ".join(f"{r} {np.mean(h):.2f} of {len(h)}" for r, h in roles.items() if h)
        print(f"{spec.name} {kind:4s}: recall {parts}")


if __name__ == "__main__":
    main()
