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

Windows are those of :func:`taskverify.geometry.windows.target_window` around the target's
box (the frame-0 cut-out's mask at the tracked pose), as the estimator makes them around
the detected target. :func:`render` draws one augmented crop of a source: the window
jittered in place and size, a near miss placed afresh, photometric and sensor noise, a
horizontal flip; not a turn of the crop's hue
(``docs/experiments/verifier-hue-rotation.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from taskverify.dataset import Episode, Workspace, read_cameras, read_json, safe_relpath
from taskverify.geometry import triangulate
from taskverify.geometry.windows import CONTEXT, CROP, MIN_WINDOW_PX, crop, target_window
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
    kind: str  # "hold", "capture", "approach", "near_miss", "alone" (+ "_composite")
    target_xy: tuple[float, float] | None = None
    miss: NearMiss | None = None
    camera: str = ""
    target_pose: tuple[float, float, float, float] | None = None  # x, y, theta, scale
    # cut-outs pasted first, (cut, x, y, rotation, scale): a composite on an empty scene
    pastes: tuple = ()


def _box_window(
    cut: Cutout, pose: dict, size, context: float = CONTEXT
) -> tuple[float, float, float] | None:
    box = pose_box(cut, pose["x"], pose["y"], pose["theta"], pose.get("scale", 1.0), size)
    if box is None:
        return None
    w = target_window(box, context)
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


def crop_sources(
    ws: Workspace, spec: TaskSpec, src: TaskSources, context: float = CONTEXT
) -> list[CropSource]:
    """Every done / not-done source of one task's learned instances (module docstring);
    windows ``context`` times the target box's longer side."""
    root = ws.extraction(spec.name)
    traj_path = root / "trajectories.json"
    traj = read_json(traj_path)
    learned = {i.name for i in spec.instances_in("learned")}
    cams = read_cameras(ws.cameras_json(spec.name))
    cuts = _frame0_cutouts(src)
    out: list[CropSource] = []
    misses: dict[tuple[str, str], NearMiss] = {}  # (episode, camera)
    scenes = _empty_scenes(ws, spec)
    for demo in traj.get("demos", []):
        inst = demo.get("instance")
        if inst not in learned:
            continue
        rel = demo.get("episode", "")
        ep = Episode.load(safe_relpath(ws.root, rel, traj_path))
        frames = demo.get("frames", [])
        target_3d = _target_position(frames, cams)
        descent = _descent_labels(frames, cams, target_3d, spec)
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
                misses[(rel, cam)] = miss
            for fr in frames:
                phase = fr.get("phase")
                t = fr.get("views", {}).get(cam, {}).get("target")
                if phase is None or not _tracked(t):
                    continue
                label = None
                if APPROACH_PHASE < phase < HOLD_PHASE:
                    label = descent.get(int(fr["index"]))
                    if label is None:
                        continue
                image = ep.image(int(fr["index"]), cam)
                size = (image.shape[1], image.shape[0])
                win = _box_window(ct, t, size, context)
                if win is None:
                    continue
                txy = (float(t["x"]), float(t["y"]))
                pose = (txy[0], txy[1], float(t["theta"]), float(t.get("scale", 1.0)))
                common = {"camera": cam, "target_pose": pose}
                if label is not None:
                    kind = "descent_done" if label else "descent"
                    out.append(CropSource(image, win, label, spec.name, inst, kind, txy, **common))
                    continue
                if phase >= HOLD_PHASE:
                    out.append(CropSource(image, win, 1, spec.name, inst, "hold", txy, **common))
                    continue
                out.append(CropSource(image, win, 0, spec.name, inst, "approach", txy, **common))
                o = fr["views"][cam].get("object")
                if phase <= ALONE_PHASE and miss is not None and _clear_of(o, co, win, size):
                    out.append(CropSource(image, win, 0, spec.name, inst, "alone", txy, **common))
                    out.append(
                        CropSource(image, win, 0, spec.name, inst, "near_miss", txy, miss, **common)
                    )
        out += _composites(spec, scenes, cuts, src, rel, inst, misses, out, context)
    for cap in traj.get("success", []):
        inst = cap.get("instance")
        if inst not in learned:
            continue
        ep = Episode.load(safe_relpath(ws.root, cap.get("episode", ""), traj_path))
        for fr in cap.get("frames", []):
            for cam, v in fr.get("views", {}).items():
                if not _tracked(v) or "box" not in v:
                    continue
                win = target_window([float(b) for b in v["box"]], context)
                if win[2] < MIN_WINDOW_PX:
                    continue
                image = ep.image(int(fr["index"]), cam)
                out.append(CropSource(image, win, 1, spec.name, inst, "capture", camera=cam))
    return out


def _empty_scenes(ws: Workspace, spec: TaskSpec) -> dict[str, list[np.ndarray]]:
    """Camera -> frames of the task's empty-scene captures (``recordings/<task>/background``)."""
    from taskverify.dataset import find_episodes

    out: dict[str, list[np.ndarray]] = {}
    for ep in find_episodes(ws.episodes_dir(spec.name, "background")):
        for i in range(len(ep)):
            for cam in ep.cameras:
                out.setdefault(cam, []).append(ep.image(i, cam))
    return out


COMPOSITES_PER_DEMO = 8  # target poses of a demonstration, per camera, composited


def _composites(
    spec: TaskSpec,
    scenes: dict[str, list[np.ndarray]],
    cuts: dict,
    src: TaskSources,
    episode: str,
    inst: str,
    misses: dict,
    real: list[CropSource],
    context: float = CONTEXT,
) -> list[CropSource]:
    """Composites on the empty-scene captures for one demonstration, per camera: the
    target alone and with a near miss where the demonstration had it (its frame-0 cut-out
    at a tracked pose), and the instance's success cut-outs at the same spots.

    Where the object never leaves the target's neighbourhood (a large part, a short
    approach), these are the only views of the target alone; done composites keep the
    pasting itself from becoming a cue for "not done"."""
    out: list[CropSource] = []
    for cam, bgs in sorted(scenes.items()):
        ct = cuts.get((episode, cam, "target"))
        if ct is None or not bgs:
            continue
        miss = misses.get((episode, cam))
        succ = [c for c in src.cutouts.get(("success", cam), []) if c.instance == inst]
        poses = [
            s
            for s in real
            if s.kind == "approach" and s.instance == inst and s.camera == cam and s.target_pose
        ]
        step = max(1, len(poses) // COMPOSITES_PER_DEMO)
        for k, s in enumerate(poses[::step][:COMPOSITES_PER_DEMO]):
            bg = bgs[k % len(bgs)]
            x, y, theta, scale = s.target_pose
            put = ((ct, x, y, theta - ct.theta, scale / max(ct.scale, 1e-6)),)
            common = {"camera": cam, "target_pose": s.target_pose, "pastes": put}
            kind = "alone_composite"
            out.append(CropSource(bg, s.window, 0, spec.name, inst, kind, (x, y), **common))
            if miss is not None:
                kind = "near_miss_composite"
                out.append(
                    CropSource(bg, s.window, 0, spec.name, inst, kind, (x, y), miss, **common)
                )
            for c in succ:
                box = pose_box(c, x, y, c.theta, c.scale, (bg.shape[1], bg.shape[0]))
                if box is None:
                    continue
                win = target_window(box, context)
                put_s = ((c, x, y, 0.0, 1.0),)
                kind = "capture_composite"
                out.append(CropSource(bg, win, 1, spec.name, inst, kind, camera=cam, pastes=put_s))
    return out


DESCENT_FAR = 1.5  # a descent frame this many depth tolerances from the hold: not done
DESCENT_NEAR = 0.5  # and within this many (in every camera that sees it): done


def _descent_labels(frames: list[dict], cams, target_3d, spec: TaskSpec) -> dict[int, int]:
    """Frame index -> label for the demonstration's final descent (phase between
    ``APPROACH_PHASE`` and ``HOLD_PHASE``), where the task finishes.

    Per camera, the object's tracked centre is compared with its median over the hold
    (phase >= ``HOLD_PHASE``), in units of the depth tolerance as that camera sees it at
    the target (pixels per metre along the world's up): a frame farther than
    ``DESCENT_FAR`` in any camera is not done (a peg entering its hole, a plier just over
    its strip: the near misses a demonstration does show); one within ``DESCENT_NEAR`` in
    every camera that tracks the object is done; the rest are left out. The comparison
    is within one demonstration, so the parts' tracking offsets cancel.
    """
    if target_3d is None:
        return {}
    tol = spec.success.depth
    hold: dict[str, np.ndarray] = {}
    scale: dict[str, float] = {}
    for cam in cams:
        xy = [
            (fr["views"][cam]["object"]["x"], fr["views"][cam]["object"]["y"])
            for fr in frames
            if (fr.get("phase") or 0.0) >= HOLD_PHASE
            and _tracked(fr.get("views", {}).get(cam, {}).get("object"))
        ]
        if xy:
            hold[cam] = np.median(np.asarray(xy, float), axis=0)
            up, _ = _metric_axes(cams[cam], target_3d)
            scale[cam] = max(float(np.linalg.norm(up)) * tol, 1.0)
    out = {}
    for fr in frames:
        phase = fr.get("phase")
        if phase is None or not APPROACH_PHASE < phase < HOLD_PHASE:
            continue
        ratios = []
        for cam, ref in hold.items():
            o = fr.get("views", {}).get(cam, {}).get("object")
            if _tracked(o):
                ratios.append(float(np.hypot(o["x"] - ref[0], o["y"] - ref[1])) / scale[cam])
        if not ratios:
            continue
        if max(ratios) > DESCENT_FAR:
            out[int(fr["index"])] = 0
        elif max(ratios) < DESCENT_NEAR and len(ratios) == len(hold):
            out[int(fr["index"])] = 1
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
    seed : int
    """

    def __init__(self, spec_of: dict, size: int = CROP, seed: int = 0):
        self.spec_of = spec_of
        self.size = int(size)
        self._aug = _photometric(seed)

    def render(self, s: CropSource, rng: np.random.Generator) -> np.ndarray:
        """One (size, size, 3) uint8 crop of ``s``."""
        image = s.image
        if s.pastes or s.miss is not None:
            image = image.copy()
        for cut, x, y, rotation, scale in s.pastes:
            paste(image, cut, x, y, rotation, scale, "gaussian", rng)
        if s.miss is not None and s.target_xy is not None:
            self._place_miss(image, s, rng)
        cx, cy, side = s.window
        jitter = rng.uniform(-0.08, 0.08, 2) * side
        window = (cx + jitter[0], cy + jitter[1], side * math.exp(rng.uniform(-0.15, 0.15)))
        out = crop(image, window, self.size)
        out = self._aug(image=out)["image"]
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
