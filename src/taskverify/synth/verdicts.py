"""The success verifier's training crops, from what a user has recorded.

Everything here comes from the extraction stage (``trajectories.json``, ``cutouts.json``)
and the recordings themselves; no ground truth is read. Per learned instance and camera:

* **done** (label 1): the demonstrations' final hold (phase >= ``HOLD_PHASE``; a
  demonstration ends with the task done and held still, the recording convention) and
  every success capture (window from its extracted success box);
* **not done** (label 0):

  - the demonstrations' frames before the finish (phase <= ``APPROACH_PHASE``);
  - *near misses* (:class:`NearMiss`): a demonstration frame early in its approach, where
    the target stands alone, with the object's model-view cut-out pasted where the
    demonstration finished in that camera, moved *past the task's tolerances*
    (``[success]`` of the spec, converted to pixels at the target's depth): over the goal
    (``depth``), beside it (``position``), or turned (``angle``); the object held just
    over or beside its target, which the demonstrations never show;
  - the target alone (the same frames, nothing pasted).

Windows are those of :func:`taskverify.models.verifier.target_window` around the target's
box (the frame-0 cut-out's mask at the tracked pose), as the estimator makes them around
the detected target. :func:`render` draws one augmented crop of a source: the window
jittered in place and size, a near miss placed afresh, photometric and sensor noise, a
horizontal flip, and with probability ``recolor`` the whole crop's hue turned (novel parts
come in other colours).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from taskverify.dataset import Episode, Workspace, read_cameras, read_json, safe_relpath
from taskverify.geometry import triangulate
from taskverify.models.verifier import CONTEXT, CROP, MIN_WINDOW_PX, crop, target_window
from taskverify.synth.compose import Cutout, paste
from taskverify.synth.real import _frame0_cutouts, pose_box
from taskverify.synth.sources import TaskSources
from taskverify.tasks import TaskSpec

HOLD_PHASE = 0.92  # demonstration frames at or after this are the finished task, held
APPROACH_PHASE = 0.75  # and at or before this the task is not yet done
ALONE_PHASE = 0.5  # near misses are pasted into frames up to this phase (target alone)
NEAR_MISS_SCALE = (1.5, 6.0)  # how far past a tolerance a near miss is (factor range)


@dataclass
class NearMiss:
    """Where a demonstration finished in one camera, relative to the target (pixels), and
    how the task's tolerances look there.

    ``offset`` (2,) px from the target's centre to the object's at the finish; ``theta``
    and ``scale`` the object's pose there; ``up`` (2,) px per metre along the world's up;
    ``side`` (2, 2) px per metre along the table's two axes.
    """

    cut: Cutout
    offset: np.ndarray
    theta: float
    scale: float
    up: np.ndarray
    side: np.ndarray


@dataclass
class CropSource:
    """One frame and camera to crop from: its image, the target window and the label."""

    image: np.ndarray
    window: tuple[float, float, float]
    label: int
    task: str
    instance: str
    kind: str  # "hold", "capture", "approach", "near_miss", "alone"
    target_xy: tuple[float, float] | None = None
    miss: NearMiss | None = None


def _box_window(cut: Cutout, pose: dict, size) -> tuple[float, float, float] | None:
    box = pose_box(cut, pose["x"], pose["y"], pose["theta"], pose.get("scale", 1.0), size)
    if box is None:
        return None
    w = target_window(box, CONTEXT)
    return w if w[2] >= MIN_WINDOW_PX else None


def _tracked(v) -> bool:
    return bool(v) and not v.get("lost", True)


def _finish(frames: list[dict], cam: str) -> tuple[dict, dict] | None:
    """The object's and target's tracked poses at the latest frame of ``cam`` where both
    are tracked (phase >= ALONE_PHASE): where the demonstration finished, or as close to it
    as the object stayed in view (a peg sinking into its hole is lost on the way)."""
    for fr in sorted(frames, key=lambda f: -(f.get("phase") or 0.0)):
        if (fr.get("phase") or 0.0) < ALONE_PHASE:
            return None
        v = fr.get("views", {}).get(cam, {})
        if _tracked(v.get("object")) and _tracked(v.get("target")):
            return v["object"], v["target"]
    return None


def _metric_axes(camera, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels per metre at ``point`` (3,) along world up (2,) and the table's x, y (2, 2)."""
    base = camera.project(point[None])[0]
    d = 0.01
    steps = np.array([[0, 0, d], [d, 0, 0], [0, d, 0]], float)
    uv = camera.project(point[None] + steps) - base
    return uv[0] / d, uv[1:] / d


def crop_sources(ws: Workspace, spec: TaskSpec, src: TaskSources) -> list[CropSource]:
    """Every done / not-done source of one task's learned instances (module docstring)."""
    root = ws.extraction(spec.name)
    traj_path = root / "trajectories.json"
    traj = read_json(traj_path)
    learned = {i.name for i in spec.instances_in("learned")}
    cams = read_cameras(ws.cameras_json(spec.name))
    cuts = _frame0_cutouts(src)
    out: list[CropSource] = []
    for demo in traj.get("demos", []):
        inst = demo.get("instance")
        if inst not in learned:
            continue
        rel = demo.get("episode", "")
        ep = Episode.load(safe_relpath(ws.root, rel, traj_path))
        frames = demo.get("frames", [])
        target_3d = _target_position(frames, cams)
        for cam in ep.cameras:
            co, ct = cuts.get((rel, cam, "object")), cuts.get((rel, cam, "target"))
            if ct is None:
                continue
            miss = None
            fin = _finish(frames, cam)
            if co is not None and fin is not None and target_3d is not None and cam in cams:
                o, t = fin
                up, side = _metric_axes(cams[cam], target_3d)
                miss = NearMiss(
                    co,
                    np.array([o["x"] - t["x"], o["y"] - t["y"]], float),
                    float(o["theta"]),
                    float(o.get("scale", 1.0)),
                    up,
                    side,
                )
            for fr in frames:
                phase = fr.get("phase")
                t = fr.get("views", {}).get(cam, {}).get("target")
                if phase is None or not _tracked(t):
                    continue
                if APPROACH_PHASE < phase < HOLD_PHASE:
                    continue
                image = ep.image(int(fr["index"]), cam)
                size = (image.shape[1], image.shape[0])
                win = _box_window(ct, t, size)
                if win is None:
                    continue
                txy = (float(t["x"]), float(t["y"]))
                if phase >= HOLD_PHASE:
                    out.append(CropSource(image, win, 1, spec.name, inst, "hold", txy))
                    continue
                out.append(CropSource(image, win, 0, spec.name, inst, "approach", txy))
                o = fr["views"][cam].get("object")
                if phase <= ALONE_PHASE and miss is not None and _clear_of(o, co, win, size):
                    out.append(CropSource(image, win, 0, spec.name, inst, "alone", txy))
                    out.append(CropSource(image, win, 0, spec.name, inst, "near_miss", txy, miss))
    for cap in traj.get("success", []):
        inst = cap.get("instance")
        if inst not in learned:
            continue
        ep = Episode.load(safe_relpath(ws.root, cap.get("episode", ""), traj_path))
        for fr in cap.get("frames", []):
            for cam, v in fr.get("views", {}).items():
                if not _tracked(v) or "box" not in v:
                    continue
                win = target_window([float(b) for b in v["box"]], CONTEXT)
                if win[2] < MIN_WINDOW_PX:
                    continue
                image = ep.image(int(fr["index"]), cam)
                out.append(CropSource(image, win, 1, spec.name, inst, "capture"))
    return out


def _target_position(frames: list[dict], cams) -> np.ndarray | None:
    """The resting target's 3-D centre: the median over frames triangulated from its
    tracked centres in every camera (None where no frame has two)."""
    names = sorted(cams)
    pts = []
    for fr in frames:
        views = fr.get("views", {})
        uv = [views.get(c, {}).get("target") for c in names]
        if len(names) < 2 or not all(_tracked(v) for v in uv):
            continue
        pts.append(np.array([[v["x"], v["y"]] for v in uv], float))
    if not pts:
        return None
    p = triangulate([cams[c] for c in names], np.stack(pts, axis=1))
    p = p[np.all(np.isfinite(p), axis=1)]
    return np.median(p, axis=0) if len(p) else None


def _clear_of(o, co: Cutout | None, win, size) -> bool:
    """Whether the object (tracked pose ``o``) stays out of the window: the target alone."""
    if not _tracked(o) or co is None:
        return True
    box = pose_box(co, o["x"], o["y"], o["theta"], o.get("scale", 1.0), size)
    if box is None:
        return True
    cx, cy, side = win
    h = side / 2
    return box[2] < cx - h or box[0] > cx + h or box[3] < cy - h or box[1] > cy + h


# ------------------------------------------------------------------------------ rendering
def _photometric(seed: int):
    import albumentations as A

    return A.Compose(
        [
            A.ColorJitter(brightness=0.3, contrast=0.3, saturation=0.3, hue=0.03, p=0.8),
            A.OneOf([A.GaussianBlur(blur_limit=(3, 5)), A.MotionBlur(blur_limit=(3, 5))], p=0.3),
            A.GaussNoise(std_range=(0.01, 0.05), p=0.4),
            A.ImageCompression(quality_range=(50, 95), p=0.3),
            A.ToGray(p=0.1),
        ],
        seed=seed,
    )


class CropRenderer:
    """Draws augmented crops of :class:`CropSource` objects (module docstring).

    Parameters
    ----------
    spec_of : dict task name -> TaskSpec (for the tolerances of near misses)
    size : int
        Crop side, pixels.
    recolor : float
        Probability of turning a crop's hue by a random fraction of the circle.
    seed : int
    """

    def __init__(self, spec_of: dict, size: int = CROP, recolor: float = 0.5, seed: int = 0):
        self.spec_of = spec_of
        self.size = int(size)
        self.recolor = float(recolor)
        self._aug = _photometric(seed)

    def render(self, s: CropSource, rng: np.random.Generator) -> np.ndarray:
        """One (size, size, 3) uint8 crop of ``s``."""
        image = s.image
        if s.miss is not None and s.target_xy is not None:
            image = image.copy()
            self._place_miss(image, s, rng)
        cx, cy, side = s.window
        jitter = rng.uniform(-0.08, 0.08, 2) * side
        window = (cx + jitter[0], cy + jitter[1], side * math.exp(rng.uniform(-0.15, 0.15)))
        out = crop(image, window, self.size)
        out = self._aug(image=out)["image"]
        if rng.random() < self.recolor:
            hsv = cv2.cvtColor(out, cv2.COLOR_RGB2HSV)
            hsv[..., 0] = ((hsv[..., 0].astype(np.int32) + int(rng.integers(180))) % 180).astype(
                np.uint8
            )
            out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
        if rng.random() < 0.5:
            out = out[:, ::-1]
        return np.ascontiguousarray(out)

    def _place_miss(self, image: np.ndarray, s: CropSource, rng: np.random.Generator) -> None:
        """Paste the object past a tolerance of where the demonstration finished."""
        m = s.miss
        tol = self.spec_of[s.task].success
        lo, hi = NEAR_MISS_SCALE
        kind = rng.integers(3)
        a = rng.uniform(0, 2 * math.pi)
        lateral = m.side.T @ np.array([math.cos(a), math.sin(a)])  # px per metre
        turn = 0.0
        if kind == 0:  # over the goal
            delta = m.up * tol.depth * rng.uniform(lo, hi)
            delta += lateral * tol.position * rng.uniform(0.0, 1.0)
        elif kind == 1:  # beside it
            delta = lateral * max(tol.position, 0.004) * rng.uniform(lo, hi)
            delta += m.up * tol.depth * rng.uniform(0.0, 1.0)
        else:  # turned, a little over
            turn = float(rng.choice([-1.0, 1.0]) * tol.angle * rng.uniform(lo, hi / 2))
            delta = m.up * tol.depth * rng.uniform(0.3, 1.5)
        x = s.target_xy[0] + m.offset[0] + delta[0]
        y = s.target_xy[1] + m.offset[1] + delta[1]
        scale = m.scale / max(m.cut.scale, 1e-6)
        paste(image, m.cut, x, y, m.theta - m.cut.theta + turn, scale, "gaussian", rng)
