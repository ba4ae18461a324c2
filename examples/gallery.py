"""Contact sheet of the simulated world: every task x condition, labelled from the ground truth.

For each built-in task, one column per condition (``same``, ``background``, ``novel``,
``camera``) and one with the robot holding the object; each column shows the ``base``
camera above the ``side`` camera at full size (400 x 320), with the ground truth drawn on
top: object box and centre in green, target in blue (with the theta arrow of each principal
axis), the success box in yellow when the task is done, and a caption (instance, condition,
segment, success, visible fractions).

Run: ``python examples/gallery.py [--out gallery.png] [--seed N]`` (about a minute).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import cv2
import numpy as np

from taskverify.dataset import write_image
from taskverify.tasks import BUILTIN_TASKS, load_task
from taskverify.types import Pose3D
from taskverify.world.episodes import clearance_height, eval_plan
from taskverify.world.scene import CONDITIONS
from taskverify.world.sim import PyBulletWorld

COLORS = {"object": (40, 220, 60), "target": (60, 120, 255), "success": (255, 220, 0)}
# which moment of an evaluation episode each condition's cell shows
SEGMENT_FOR = {"same": "hold", "background": "touch", "novel": "hover", "camera": "approach"}


def draw_truth(image: np.ndarray, view: dict, caption: list[str]) -> np.ndarray:
    """``image`` (H, W, 3) RGB with the truth of one camera drawn on it (a copy)."""
    img = np.ascontiguousarray(image.copy())
    s = view["success"]
    if s["box"] is not None:
        x0, y0, x1, y1 = (round(v) for v in s["box"])
        cv2.rectangle(img, (x0 - 3, y0 - 3), (x1 + 3, y1 + 3), COLORS["success"], 2)
    for role in ("target", "object"):
        v = view[role]
        color = COLORS[role]
        if v["box"] is not None:
            x0, y0, x1, y1 = (round(c) for c in v["box"])
            cv2.rectangle(img, (x0, y0), (x1, y1), color, 1)
        if v["x"] is not None:
            c = np.array([v["x"], v["y"]])
            d = 22.0 * np.array([math.cos(v["theta"]), math.sin(v["theta"])])
            p0, p1 = np.round(c - d).astype(int), np.round(c + d).astype(int)
            cv2.arrowedLine(img, tuple(p0.tolist()), tuple(p1.tolist()), color, 1, tipLength=0.25)
            cv2.circle(img, tuple(np.round(c).astype(int).tolist()), 3, color, -1)
    band = img[: 8 + 13 * len(caption)]
    band[:] = (band * 0.45).astype(np.uint8)  # a dark band keeps the captions legible
    for i, line in enumerate(caption):
        cv2.putText(
            img,
            line,
            (4, 13 + 13 * i),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.38,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
    return img


def _caption(task, inst, condition, segment, truth, cam):
    v = truth["views"][cam]
    k = "-" if truth["phase"] is None else f"{truth['phase']:.2f}"
    vis = (
        f"visible: object {v['object']['visible_fraction']:.2f}, "
        f"target {v['target']['visible_fraction']:.2f}"
    )
    return [
        f"{task} / {cam}: {inst} [{condition}]",
        f"{segment}, success={truth['success']}, k={k}",
        vis,
    ]


def condition_cell(world: PyBulletWorld, condition: str, seed: int) -> list[np.ndarray]:
    spec = world.spec
    split = "novel" if condition == "novel" else "learned"
    insts = spec.instances_in(split)
    inst = insts[seed % len(insts)]
    world.reset(inst.name, seed=seed, condition=condition)
    plan = eval_plan(world, np.random.default_rng(seed), 40)
    want = SEGMENT_FOR[condition]
    pick = [st for st in plan if st.segment == want] or plan
    st = pick[len(pick) // 2] if want != "hold" else pick[-1]
    world.set_target_pose(st.target_pose)
    world.set_hand_visible(st.hand)
    world.set_object_pose(st.object_pose)
    obs = world.observe(st.phase)
    return [
        draw_truth(
            obs.images[c],
            obs.truth["views"][c],
            _caption(spec.name, inst.name, condition, st.segment, obs.truth, c),
        )
        for c in world.cameras
    ]


def robot_cell(spec, seed: int) -> list[np.ndarray]:
    with PyBulletWorld(spec, robot=True) as world:
        inst = spec.instances_in("learned")[seed % len(spec.instances_in("learned"))]
        world.reset(inst.name, seed=seed)
        g = world.goal_pose()
        axis = world.approach_axis()
        world.robot.move_to(
            Pose3D(g.position + axis * (clearance_height(world) + 0.03), g.quaternion)
        )
        res = world.robot.move_to(Pose3D(g.position + axis * 0.004, g.quaternion))
        obs = world.observe(None)
        seg = f"robot {res.reason}"
        return [
            draw_truth(
                obs.images[c],
                obs.truth["views"][c],
                _caption(spec.name, inst.name, "robot", seg, obs.truth, c),
            )
            for c in world.cameras
        ]


def contact_sheet(seed: int = 0) -> np.ndarray:
    """The whole sheet, RGB uint8: one block of rows per task."""
    blocks = []
    for t, task in enumerate(BUILTIN_TASKS):
        spec = load_task(task)
        cols = []
        with PyBulletWorld(spec) as world:
            for c, condition in enumerate(CONDITIONS):
                cols.append(condition_cell(world, condition, seed + 10 * t + c))
        cols.append(robot_cell(spec, seed + t))
        blocks.append(np.concatenate([np.concatenate(col, axis=0) for col in cols], axis=1))
        blocks.append(np.full((6, blocks[-1].shape[1], 3), 255, np.uint8))
    return np.concatenate(blocks[:-1], axis=0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="gallery.png", help="output PNG (default gallery.png)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    sheet = contact_sheet(args.seed)
    write_image(Path(args.out), sheet)
    print(f"wrote {args.out} ({sheet.shape[1]} x {sheet.shape[0]})")


if __name__ == "__main__":
    main()
