"""Synthetic test images: a flat part drawn at a known similarity transform on clutter.

The part is a polygon (in part-frame pixels at scale 1, centred near the origin) with a
second-colour patch, drawn anti-aliased; the background is a smooth random texture with a
few random rectangles. Because the transform is known exactly, so is where the model's
centre and axis land in every image.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

# an asymmetric part (a tapered bar with a notch): no in-plane symmetry
ASYMMETRIC = np.array(
    [[-40, -12], [30, -12], [44, -4], [44, 6], [30, 12], [0, 12], [-6, 4], [-14, 12], [-40, 12]],
    float,
)
# a rectangle: 2-fold symmetric outline (and symmetric colours)
RECTANGLE = np.array([[-36, -14], [36, -14], [36, 14], [-36, 14]], float)


def background(rng: np.random.Generator, size=(400, 320), clutter: int = 6) -> np.ndarray:
    """A smooth random texture with ``clutter`` random rectangles, (H, W, 3) uint8 RGB."""
    w, h = size
    low = rng.uniform(60, 200, (h // 40 + 2, w // 40 + 2, 3)).astype(np.float32)
    img = cv2.resize(low, (w, h), interpolation=cv2.INTER_CUBIC)
    img += rng.normal(0, 4, img.shape).astype(np.float32)
    img = np.clip(img, 0, 255).astype(np.uint8)
    for _ in range(clutter):
        x0, y0 = rng.integers(0, w - 30), rng.integers(0, h - 30)
        ww, hh = rng.integers(10, 45, 2)
        color = tuple(int(c) for c in rng.integers(20, 235, 3))
        cv2.rectangle(img, (int(x0), int(y0)), (int(x0 + ww), int(y0 + hh)), color, -1)
    return img


def transform(points: np.ndarray, pose) -> np.ndarray:
    """Part-frame points (N, 2) moved by ``pose`` = (x, y, angle, scale) -> pixels (N, 2)."""
    x, y, a, s = pose
    c, sn = math.cos(a) * s, math.sin(a) * s
    p = np.asarray(points, float)
    return np.stack([x + c * p[:, 0] - sn * p[:, 1], y + sn * p[:, 0] + c * p[:, 1]], axis=1)


def draw_part(
    image: np.ndarray,
    polygon: np.ndarray,
    pose,
    color=(200, 40, 30),
    color2=(250, 210, 40),
    patch: bool = True,
) -> np.ndarray:
    """Draw the part in place; returns its mask (H, W) bool (pixels at least half covered)."""
    h, w = image.shape[:2]
    shift = 4
    pts = np.round(transform(polygon, pose) * (1 << shift)).astype(np.int32)
    cover = np.zeros((h, w), np.uint8)
    cv2.fillPoly(cover, [pts], 255, lineType=cv2.LINE_AA, shift=shift)
    layer = np.zeros_like(image)
    cv2.fillPoly(layer, [pts], color, lineType=cv2.LINE_AA, shift=shift)
    if patch:
        x0, x1 = polygon[:, 0].min(), polygon[:, 0].max()
        y0, y1 = polygon[:, 1].min(), polygon[:, 1].max()
        px = x0 + 0.1 * (x1 - x0)
        sq = np.array(
            [
                [px, y0 + 0.25 * (y1 - y0)],
                [px + 0.25 * (x1 - x0), y0 + 0.25 * (y1 - y0)],
                [px + 0.25 * (x1 - x0), y1 - 0.25 * (y1 - y0)],
                [px, y1 - 0.25 * (y1 - y0)],
            ]
        )
        spts = np.round(transform(sq, pose) * (1 << shift)).astype(np.int32)
        cv2.fillPoly(layer, [spts], color2, lineType=cv2.LINE_AA, shift=shift)
    a = cover.astype(np.float32)[..., None] / 255.0
    image[:] = np.clip(image * (1 - a) + layer * a + 0.5, 0, 255).astype(np.uint8)
    return cover >= 128


def occlude(
    image: np.ndarray, polygon: np.ndarray, pose, fraction: float, color=(90, 90, 95)
) -> None:
    """Cover about ``fraction`` of the part's length (its +x end) with a grey slab."""
    x0, x1 = polygon[:, 0].min(), polygon[:, 0].max()
    y0, y1 = polygon[:, 1].min(), polygon[:, 1].max()
    cut = x1 - fraction * (x1 - x0)
    slab = np.array([[cut, y0 - 12], [x1 + 12, y0 - 12], [x1 + 12, y1 + 12], [cut, y1 + 12]])
    pts = np.round(transform(slab, pose)).astype(np.int32)
    cv2.fillPoly(image, [pts], color)


def scene(rng, polygon, pose, occlusion: float = 0.0, size=(400, 320), patch=True):
    """An image with the part at ``pose``; returns (image, mask of the visible part)."""
    img = background(rng, size)
    mask = draw_part(img, polygon, pose, patch=patch)
    if occlusion > 0:
        before = img.copy()
        occlude(img, polygon, pose, occlusion)
        mask &= np.all(img == before, axis=2)
    return img, mask


# --------------------------------------------------------------------------- 3-D scenes
def cameras_3d(size=(400, 320)):
    """Two calibrated cameras looking at the origin from clearly different directions."""
    from taskverify.geometry import PinholeCamera

    w, h = size
    return {
        "base": PinholeCamera.look_at(
            "base", [-0.45, -0.35, 0.50], [0.0, 0.0, 0.02], fov_y_deg=40.0, width=w, height=h
        ),
        "side": PinholeCamera.look_at(
            "side", [0.20, 0.55, 0.40], [0.0, 0.0, 0.02], fov_y_deg=40.0, width=w, height=h
        ),
    }


def plate(length: float, width: float) -> np.ndarray:
    """Corners (4, 3) of a horizontal rectangle centred on the origin, long side along x."""
    return np.array(
        [
            [-length / 2, -width / 2, 0],
            [length / 2, -width / 2, 0],
            [length / 2, width / 2, 0],
            [-length / 2, width / 2, 0],
        ],
        float,
    )


def place(points: np.ndarray, position, yaw: float) -> np.ndarray:
    """Rotate points (N, 3) by ``yaw`` about z and move them to ``position``."""
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return np.asarray(points) @ R.T + np.asarray(position, float)


def render_plate(image, camera, corners, color, patch_color=None) -> np.ndarray:
    """Draw a 3-D planar rectangle (corners (4, 3)) into ``image``; returns its mask.

    With ``patch_color`` the quarter of the plate at its first two corners' end is drawn
    in that colour (the part then has no 2-fold symmetry).
    """
    h, w = image.shape[:2]
    shift = 4
    uv = camera.project(corners)
    cover = np.zeros((h, w), np.uint8)
    pts = np.round(uv * (1 << shift)).astype(np.int32)
    cv2.fillPoly(cover, [pts], 255, lineType=cv2.LINE_AA, shift=shift)
    layer = np.zeros_like(image)
    cv2.fillPoly(layer, [pts], color, lineType=cv2.LINE_AA, shift=shift)
    if patch_color is not None:
        a, b, c_, d = corners
        q = np.stack([a, a + 0.3 * (b - a), d + 0.3 * (c_ - d), d])
        qp = np.round(camera.project(q) * (1 << shift)).astype(np.int32)
        cv2.fillPoly(layer, [qp], patch_color, lineType=cv2.LINE_AA, shift=shift)
    alpha = cover.astype(np.float32)[..., None] / 255.0
    image[:] = np.clip(image * (1 - alpha) + layer * alpha + 0.5, 0, 255).astype(np.uint8)
    return cover >= 128


def _part_truth(camera, corners, visible_mask, order: int) -> dict:
    from taskverify.geometry.angles import wrap_to_symmetry

    centre = corners.mean(axis=0)
    axis = corners[1] - corners[0]
    uv = camera.project(centre)
    theta = float(camera.inplane_angle(centre, axis))
    ys, xs = np.nonzero(visible_mask)
    box = (
        [float(xs.min()) - 0.5, float(ys.min()) - 0.5, float(xs.max()) + 0.5, float(ys.max()) + 0.5]
        if len(xs)
        else None
    )
    return {
        "x": float(uv[0]),
        "y": float(uv[1]),
        "theta": float(wrap_to_symmetry(theta, order)),
        "box": box,
        "visible": bool(len(xs) >= 20),
        "visible_fraction": 1.0,
        "pixels": int(len(xs)),
    }


def make_recording(
    root, task: str = "insertion", order: int = 2, frames: int = 8, success: int = 2, seed: int = 0
) -> dict:
    """A tiny workspace: cameras.json, one demo and ``success`` success captures.

    The object is a red plate (6 x 2 cm, a yellow patch at one end) carried along a line
    toward a grey target plate (10 x 6 cm) resting on the table; both are planar, so the
    projection of a plate's centre is (to well under a pixel) its mask's centroid. Each
    frame's ``truth`` follows the simulator's format.

    Returns
    -------
    dict with ``cameras`` (name -> PinholeCamera) and ``object_positions`` ((T, 3) m),
    ``target_position`` ((3,) m).
    """
    from pathlib import Path

    from taskverify.dataset import EpisodeWriter, Workspace, write_cameras

    rng = np.random.default_rng(seed)
    ws = Workspace(root)
    ws.create(profile="quick", seed=0)
    cams = cameras_3d()
    write_cameras(ws.cameras_json(task), cams)
    backgrounds = {c: background(rng, clutter=4) for c in cams}
    obj = plate(0.06, 0.02)
    tgt = plate(0.10, 0.06)
    tgt_pos = np.array([0.0, 0.0, 0.0])
    start = np.array([0.08, -0.07, 0.08])  # clear of the target in both views
    goal = np.array([0.0, 0.0, 0.01])
    positions = start + (goal - start) * np.linspace(0, 1, frames)[:, None]
    yaws = np.linspace(0.5, 0.0, frames)
    labels = {"object": 1, "target": 2, "hand": 3}

    def frame(o_pos, o_yaw, t_pos, t_yaw):
        images, masks, views = {}, {}, {}
        for name, cam in cams.items():
            img = backgrounds[name].copy()
            tc = place(tgt, t_pos, t_yaw)
            oc = place(obj, o_pos, o_yaw)
            tm = render_plate(img, cam, tc, (150, 150, 160))
            om = render_plate(img, cam, oc, (200, 30, 25), (240, 210, 30))
            tm &= ~om
            lab = np.zeros(img.shape[:2], np.uint8)
            lab[tm] = labels["target"]
            lab[om] = labels["object"]
            images[name], masks[name] = img, lab
            views[name] = {
                "object": _part_truth(cam, oc, om, order),
                "target": _part_truth(cam, tc, tm, order),
                "success": {"box": None, "visible": False},
            }
        return images, masks, views

    demo = Path(ws.episodes_dir(task, "demo")) / "plate_000"
    with EpisodeWriter(
        demo,
        task=task,
        instance="plate",
        split="learned",
        kind="demo",
        cameras=list(cams),
        mask_labels=labels,
    ) as ew:
        for i in range(frames):
            images, masks, views = frame(positions[i], yaws[i], tgt_pos, 0.0)
            ew.add_frame(
                i * 0.1,
                images,
                masks,
                {"views": views, "success": False, "phase": i / max(1, frames - 1)},
            )
    for j in range(success):
        p = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04), 0.0])
        yaw = rng.uniform(-0.4, 0.4)
        images, masks, views = frame(p + np.array([0, 0, 0.001]), yaw, p, yaw)
        for name in cams:
            both = masks[name] > 0
            ys, xs = np.nonzero(both)
            views[name]["success"] = {
                "box": [
                    float(xs.min()) - 0.5,
                    float(ys.min()) - 0.5,
                    float(xs.max()) + 0.5,
                    float(ys.max()) + 0.5,
                ],
                "visible": True,
            }
        with EpisodeWriter(
            Path(ws.episodes_dir(task, "success")) / f"plate_{j:03d}",
            task=task,
            instance="plate",
            split="learned",
            kind="success",
            cameras=list(cams),
            mask_labels=labels,
        ) as ew:
            ew.add_frame(0.0, images, masks, {"views": views, "success": True, "phase": 1.0})
    return {"cameras": cams, "object_positions": positions, "target_position": tgt_pos}
