"""Scripted episodes: what the person does in each kind of recording.

Each planner takes a world that has been :meth:`~PyBulletWorld.reset` (instance loaded,
target placed) and returns one :class:`FrameState` per frame; the recorder then sets each
state and renders it. All three are "by a human" (the hand proxy holds the object):

* :func:`demo_plan`: one demonstration: a smooth, randomly curved approach from a spread-out
  start (around the target, 10-25 cm away and 8-20 cm above the goal) to the pre-goal above
  the target, the straight final approach along the target's axis, completing the task, and
  a short hold; randomly time-warped. Phase k = normalised time. In frame 0 the hand is
  not drawn: it is the *model view*, the one frame a user annotates (a mask of the whole
  object), so the annotation is not cut by the hand.
* :func:`eval_plan`: an approach, then near misses (the object brought down misaligned until
  it touches the target and rests on it, or hovering just above the goal, or partly
  inserted), then success (held) and often a retreat, so that successful and unsuccessful
  frames look alike; about 30-50% of the frames are successful. Phase k = the arc-length
  fraction of the closest point of the episode's nominal approach path, None if more than
  :data:`PHASE_MAX_DISTANCE` away.
* :func:`success_plan`: the completed assembly placed at a new spot and orientation on the
  table in every frame, with or without the hand; k = 1.

Misaligned descents use the world's contact-stopped motion, so a jammed peg rests on the
block exactly where it would.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from taskverify.types import Pose3D
from taskverify.world.paths import (
    approach_polyline,
    arc_length,
    closest_phase,
    sample_polyline,
    time_warp,
)

PHASE_MAX_DISTANCE = 0.03  # metres
FRAME_RATE = 10.0  # frames per second of evaluation and success recordings
VIEW_MARGIN_PX = 30.0


@dataclass(frozen=True)
class FrameState:
    """The scene of one frame: true poses, whether the hand shows, the phase and a label."""

    time: float
    object_pose: Pose3D
    target_pose: Pose3D
    hand: bool
    phase: float | None
    segment: str


# ------------------------------------------------------------------------------ helpers
def _in_view(world, points: np.ndarray, margin: float = VIEW_MARGIN_PX) -> bool:
    for cam in world.cameras.values():
        uv, z = cam.project(points, return_depth=True)
        if np.any(z <= 0.05) or not np.all(cam.in_image(uv, margin)):
            return False
    return True


def _centre_world(geometry, pose: Pose3D) -> np.ndarray:
    m = pose.matrix()
    return m[:3, :3] @ np.asarray(geometry.centre) + m[:3, 3]


def clearance_height(world) -> float:
    """How far above the goal (along the target's axis) the object clears the target, m."""
    _lo, tgt_hi = world.target_geometry.aabb()
    goal = world.goal_relative()
    pts = np.concatenate([_hull_points(p) for p in world.object_geometry.primitives])
    lowest = float((pts @ goal[:3, :3].T + goal[:3, 3])[:, 2].min())
    return max(0.0, float(tgt_hi[2]) - lowest) + 0.02


def _hull_points(prim) -> np.ndarray:
    from taskverify.world.shapes import primitive_hull_points

    return primitive_hull_points(prim)


def _offset_pose(
    pose: Pose3D, shift: np.ndarray, yaw: float = 0.0, axis: np.ndarray | None = None
) -> Pose3D:
    """``pose`` moved by ``shift`` (world, m) and turned by ``yaw`` about ``axis`` (world)."""
    q = pose.quaternion
    if yaw:
        q = (Rotation.from_rotvec(np.asarray(axis) * yaw) * Rotation.from_quat(q)).as_quat()
    return Pose3D(pose.position + shift, q)


def _lerp_poses(a: Pose3D, b: Pose3D, s: np.ndarray) -> list[Pose3D]:
    slerp = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([a.quaternion, b.quaternion])))
    qs = slerp(np.clip(s, 0, 1)).as_quat()
    return [
        Pose3D(a.position + (b.position - a.position) * si, q) for si, q in zip(s, qs, strict=True)
    ]


def _start_pose(
    world, rng: np.random.Generator, goal: Pose3D, axis: np.ndarray, tries: int = 40
) -> Pose3D:
    """A spread-out start: 10-25 cm from the goal sideways, 8-20 cm above, tilted and turned."""
    t = world.target_pose().matrix()
    ex, ey = t[:3, 0], t[:3, 1]
    for _ in range(tries):
        a = rng.uniform(-math.pi, math.pi)
        r = rng.uniform(0.10, 0.25)
        h = rng.uniform(0.08, 0.20)
        pos = goal.position + r * (math.cos(a) * ex + math.sin(a) * ey) + h * axis
        tilt_axis = rng.normal(size=3)
        tilt_axis -= np.dot(tilt_axis, axis) * axis
        tilt_axis /= np.linalg.norm(tilt_axis)
        rot = (
            Rotation.from_rotvec(axis * rng.uniform(-0.7, 0.7))
            * Rotation.from_rotvec(tilt_axis * rng.uniform(0.0, 0.35))
            * Rotation.from_quat(goal.quaternion)
        )
        pose = Pose3D(pos, rot.as_quat())
        if _in_view(world, _centre_world(world.object_geometry, pose)[None]):
            return pose
    return Pose3D(goal.position + 0.15 * axis, goal.quaternion)


def _path_is_free(world, poses: list[Pose3D]) -> bool:
    for p in poses:
        world.set_object_pose(p)
        if world.in_contact():
            return False
    return True


@dataclass
class _Approach:
    points: np.ndarray
    s: np.ndarray
    pre_s: float
    start: Pose3D
    goal: Pose3D

    def pose_at(self, u: float) -> Pose3D:
        """Pose at arc-length fraction ``u``: orientation reaches the goal's at the pre-goal."""
        pos = sample_polyline(self.points, self.s, np.array([u]))[0]
        k = min(1.0, u / max(self.pre_s, 1e-9))
        slerp = Slerp(
            [0.0, 1.0], Rotation.from_quat(np.stack([self.start.quaternion, self.goal.quaternion]))
        )
        return Pose3D(pos, slerp([k]).as_quat()[0])

    def phase(self, position: np.ndarray) -> float | None:
        return closest_phase(self.points, self.s, position, PHASE_MAX_DISTANCE)


def _approach(world, rng: np.random.Generator, tries: int = 10) -> _Approach:
    goal = world.goal_pose()
    axis = world.approach_axis()
    pre = goal.position + axis * clearance_height(world)
    for _ in range(tries):
        start = _start_pose(world, rng, goal, axis)
        pts, pre_i = approach_polyline(start.position, pre, goal.position, axis, rng)
        s = arc_length(pts)
        ap = _Approach(pts, s, float(s[pre_i]), start, goal)
        check = [ap.pose_at(u) for u in np.linspace(0.0, ap.pre_s, 40)]
        if _path_is_free(world, check):
            return ap
    return ap


# ------------------------------------------------------------------------------ planners
def demo_plan(world, rng: np.random.Generator, n_frames: int) -> list[FrameState]:
    """A demonstration of ``n_frames`` frames (see the module docstring)."""
    ap = _approach(world, rng)
    u = time_warp(n_frames, rng, hold_fraction=rng.uniform(0.08, 0.15))
    duration = rng.uniform(3.0, 7.0)
    target = world.target_pose()
    out = []
    for i, ui in enumerate(u):
        phase = i / max(n_frames - 1, 1)
        out.append(
            FrameState(
                duration * phase,
                ap.pose_at(float(ui)),
                target,
                i > 0,  # frame 0 is the model view: the object seen whole
                phase,
                "hold" if ui >= 1.0 else "approach",
            )
        )
    return out


def _allocate(n: int, weights: dict) -> dict:
    """Split ``n`` frames in proportion to ``weights`` (largest remainders)."""
    total = sum(weights.values())
    raw = {k: w / total * n for k, w in weights.items()}
    out = {k: math.floor(v) for k, v in raw.items()}
    rest = n - sum(out.values())
    for k in sorted(raw, key=lambda k: raw[k] - out[k], reverse=True)[:rest]:
        out[k] += 1
    return out


def _miss_offset(world, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """A lateral offset (world, m) and a yaw error (rad) that miss the goal."""
    spec, inst = world.spec, world.instance
    tol = spec.success
    clearance = float(spec.parameters.get("clearance", 0.0))
    t = world.target_pose().matrix()
    a = rng.uniform(-math.pi, math.pi)
    direction = math.cos(a) * t[:3, 0] + math.sin(a) * t[:3, 1]
    lo = max(1.5 * tol.position, 2.0 * clearance + 0.0005)
    mag = rng.uniform(lo, 5.0 * tol.position)
    yaw = 0.0
    if inst.yaw_symmetry != 0 and rng.random() < 0.4:  # turned instead (not a round peg)
        period = 2 * math.pi / inst.yaw_symmetry
        hi = min(0.45 * period, 1.0)
        yaw = float(rng.choice([-1.0, 1.0]) * rng.uniform(min(2.0 * tol.angle, hi), hi))
        mag *= rng.uniform(0.0, 0.5)
    return direction * mag, yaw


def eval_plan(world, rng: np.random.Generator, n_frames: int) -> list[FrameState]:
    """An evaluation episode of ``n_frames`` frames (see the module docstring)."""
    ap = _approach(world, rng)
    goal, axis = ap.goal, world.approach_axis()
    target = world.target_pose()
    tol = world.spec.success
    h_clear = clearance_height(world)
    pre = Pose3D(goal.position + axis * h_clear, goal.quaternion)
    retreat = rng.random() < 0.6
    n_cycles = max(2, round(n_frames / 35))
    alloc = _allocate(
        n_frames,
        {
            "approach": 0.27,
            "misses": 0.27,
            "descend": 0.10,
            "hold": 0.30 if retreat else 0.36,
            "retreat": 0.06 if retreat else 0.0,
        },
    )
    poses: list[tuple[Pose3D, str]] = []
    u = time_warp(alloc["approach"], rng) * ap.pre_s
    poses += [(ap.pose_at(float(x)), "approach") for x in u]
    # near misses: touching misaligned, hovering just above
    kinds = [("touch" if i % 2 == 0 else "hover") for i in range(n_cycles)]
    rng.shuffle(kinds)
    per = _allocate(alloc["misses"], dict.fromkeys(range(n_cycles), 1.0))
    for i, kind in enumerate(kinds):
        m = per[i]
        if m == 0:
            continue
        if kind == "touch":
            shift, yaw = _miss_offset(world, rng)
            above = _offset_pose(pre, shift, yaw, axis)
            low = _offset_pose(goal, shift, yaw, axis)
            world.set_object_pose(above)
            if world.in_contact():  # the misaligned pose already touches: stay higher
                above = _offset_pose(above, axis * 0.02)
                world.set_object_pose(above)
            rest = world.move_object(low).pose
        else:
            h = rng.uniform(1.5 * tol.depth, min(3.0 * tol.depth, h_clear))
            rest = Pose3D(goal.position + axis * h, goal.quaternion)
            above = pre
        n_down = max(1, m - max(1, m // 3) - 1)
        n_hold = max(1, m - n_down - 1)
        seq = [(above, "transit")]
        seq += [(p, kind) for p in _lerp_poses(above, rest, np.linspace(0, 1, n_down + 1)[1:])]
        seq += [(rest, kind)] * n_hold
        poses += seq[:m]
    # success: back above the goal, straight down, hold, maybe retreat
    n_desc = alloc["descend"]
    start = pre
    s = np.linspace(0.0, 1.0, n_desc + 1)[1:] ** rng.uniform(0.7, 1.3)
    poses += [(p, "insert") for p in _lerp_poses(start, goal, s)]
    poses += [(goal, "hold")] * alloc["hold"]
    if alloc["retreat"]:
        up = _lerp_poses(goal, pre, np.linspace(0, 1, alloc["retreat"] + 1)[1:])
        poses += [(p, "retreat") for p in up]
    poses = poses[:n_frames]
    while len(poses) < n_frames:
        poses.append((goal, "hold"))
    return [
        FrameState(i / FRAME_RATE, p, target, True, ap.phase(p.position), seg)
        for i, (p, seg) in enumerate(poses)
    ]


def success_plan(
    world, rng: np.random.Generator, n_frames: int, tries: int = 60
) -> list[FrameState]:
    """``n_frames`` captures of the completed assembly at random spots and orientations."""
    out = []
    spec = world.spec
    cx, cy = spec.target_position
    clutter = world.clutter_positions()
    for i in range(n_frames):
        for _ in range(tries):
            tp = world.sample_target_pose(rng, spread=(0.12, 0.16, math.pi), centre=(cx, cy))
            if clutter.size and np.min(np.linalg.norm(clutter - tp.position[:2], axis=1)) < 0.16:
                continue
            gp = world.goal_pose(tp)
            pts = np.stack(
                [_centre_world(world.object_geometry, gp), _centre_world(world.target_geometry, tp)]
            )
            if _in_view(world, pts):
                break
        out.append(FrameState(i / FRAME_RATE, gp, tp, bool(rng.random() < 0.5), 1.0, "capture"))
    return out


OUT_OF_VIEW = Pose3D(np.array([0.0, 0.0, -5.0]))  # far below the floor: not rendered


def background_plan(world, rng: np.random.Generator, n_frames: int) -> list[FrameState]:
    """``n_frames`` captures of the empty scene (no object, target or hand).

    What a user records of their workspace before the demonstrations; synthesis pastes
    the learned parts onto these frames. The look (cloth, light, sensor) is the episode's.
    """
    del rng  # the episode's seed already drew the scene's look
    return [
        FrameState(i / FRAME_RATE, OUT_OF_VIEW, OUT_OF_VIEW, False, None, "empty")
        for i in range(n_frames)
    ]
