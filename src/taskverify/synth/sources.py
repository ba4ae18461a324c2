"""What synthesis composes from: the extraction stage's cut-outs and image-plane trajectories.

Read from ``Workspace(DIR).extraction(task)`` (format documented in
:mod:`taskverify.extraction`): ``cutouts.json`` + RGBA PNGs, and ``trajectories.json``. No
ground truth is read here. Empty-scene captures (``recordings/<task>/background``), when
the recorder made them, are used as backgrounds.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from taskverify.dataset import (
    Episode,
    Workspace,
    find_episodes,
    read_image,
    read_json,
    safe_relpath,
)
from taskverify.errors import InputError
from taskverify.synth.compose import Cutout
from taskverify.tasks import TaskSpec
from taskverify.types import is_finite_number

# Positions in a manifest further than this from any image (pixels) are not positions.
MAX_PIXEL = 1e5


@dataclass
class PoseTrack:
    """Image-plane poses of one instance in one camera along its demonstrations.

    ``object`` rows are ``(x, y, theta, scale, phase)``; ``target`` rows ``(x, y, theta,
    scale)``, one per tracked (not lost) frame.
    """

    object: np.ndarray
    target: np.ndarray


@dataclass
class TaskSources:
    """Everything synthesis needs of one task."""

    spec: TaskSpec
    cutouts: dict[tuple[str, str], list[Cutout]] = field(default_factory=dict)  # (role, cam)
    tracks: dict[str, PoseTrack] = field(default_factory=dict)  # camera -> poses
    success_poses: dict[str, np.ndarray] = field(default_factory=dict)  # cam -> (N, 3) x,y,th
    cameras: list[str] = field(default_factory=list)


def load_task_sources(ws: Workspace, spec: TaskSpec) -> TaskSources:
    """Load one task's extraction outputs: cut-outs, image-plane tracks, success poses.

    Parameters
    ----------
    ws : Workspace
    spec : TaskSpec

    Returns
    -------
    TaskSources

    Raises
    ------
    InputError
        A missing or malformed ``cutouts.json`` or ``trajectories.json``, or a cut-out
        image, named with the file.
    """
    root = ws.extraction(spec.name)
    cut_path, traj_path = root / "cutouts.json", root / "trajectories.json"
    for p in (cut_path, traj_path):
        if not p.is_file():
            raise InputError(
                p,
                f"missing: run `taskverify extract {ws.root}` first "
                "(synthesis needs the extraction outputs)",
            )
    traj = read_json(traj_path)
    _check_trajectories(traj, traj_path)
    src = TaskSources(spec=spec, cameras=list(traj.get("cameras", [])))
    obj_rows: dict[str, list] = defaultdict(list)
    tgt_rows: dict[str, list] = defaultdict(list)
    learned = {i.name for i in spec.instances_in("learned")}
    scale_of: dict[tuple[str, int, str, str], float] = {}
    for d, demo in enumerate(_list(traj, "demos", traj_path)):
        if demo.get("instance") not in learned:
            continue
        for f, fr in enumerate(_list(demo, "frames", traj_path, f"demos[{d}]")):
            for cam, view in fr.get("views", {}).items():
                o, t = view.get("object"), view.get("target")
                for role, v in (("object", o), ("target", t)):
                    if v and not v.get("lost", False):
                        scale_of[(demo.get("episode", ""), fr.get("index", f), cam, role)] = float(
                            v.get("scale", 1.0)
                        )
                if o and not o.get("lost", False):
                    phase = fr.get("phase")
                    obj_rows[cam].append(
                        [
                            o["x"],
                            o["y"],
                            o["theta"],
                            o.get("scale", 1.0),
                            0.0 if phase is None else phase,
                        ]
                    )
                if t and not t.get("lost", False):
                    tgt_rows[cam].append([t["x"], t["y"], t["theta"], t.get("scale", 1.0)])
    for cam in set(obj_rows) & set(tgt_rows):
        src.tracks[cam] = PoseTrack(
            np.asarray(obj_rows[cam], float), np.asarray(tgt_rows[cam], float)
        )
    succ_rows: dict[str, list] = defaultdict(list)
    for s in traj.get("success", []):
        for fr in s.get("frames", []):
            for cam, v in fr.get("views", {}).items():
                if v and not v.get("lost", False) and "center" in v:
                    succ_rows[cam].append([*v["center"], v.get("theta", 0.0)])
    src.success_poses = {c: np.asarray(r, float) for c, r in succ_rows.items()}
    if not src.tracks:
        raise InputError(
            traj_path,
            "no tracked object and target poses of a learned "
            "instance: nothing to synthesise around",
        )
    for i, entry in enumerate(_list({"cutouts": read_json(cut_path)}, "cutouts", cut_path)):
        where = f"[{i}]"
        try:
            role, cam, inst = entry["role"], entry["camera"], entry["instance"]
            if not all(isinstance(v, str) for v in (role, cam, inst)):
                raise TypeError("role, camera and instance must be strings")
            origin = entry.get("source") or {}
            if not isinstance(origin, dict) or not isinstance(origin.get("frame", -1), int):
                raise TypeError("source must be an object with an integer frame")
            path = safe_relpath(root, entry["file"], cut_path)
            center = (float(entry["center"][0]), float(entry["center"][1]))
            theta = float(entry["theta"])
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise InputError(cut_path, f"bad cut-out entry: {exc}", where) from exc
        if not all(is_finite_number(v) and abs(v) <= MAX_PIXEL for v in center):
            raise InputError(cut_path, f"not a pixel position: {list(center)}", f"{where}.center")
        if not is_finite_number(theta):
            raise InputError(cut_path, f"not an angle: {theta}", f"{where}.theta")
        if inst not in learned:
            continue  # novel instances are held out of training
        rgba = read_image_rgba(path)
        srcinfo = entry.get("source") or {}
        scale = scale_of.get((srcinfo.get("episode", ""), srcinfo.get("frame", -1), cam, role), 1.0)
        try:
            origin = (str(srcinfo.get("episode", "")), int(srcinfo.get("frame", -1)))
            cut = Cutout(rgba, center, theta, spec.name, inst, role, cam, scale, origin)
        except ValueError as exc:
            raise InputError(path, str(exc)) from exc
        src.cutouts.setdefault((role, cam), []).append(cut)
    for role in ("object", "target"):
        if not any(k[0] == role for k in src.cutouts):
            raise InputError(cut_path, f"no {role} cut-out of a learned instance")
    return src


def read_image_rgba(path: Path) -> np.ndarray:
    """Read an RGBA PNG as (h, w, 4) uint8 RGBA; InputError if it is not one."""
    import cv2

    read_image(path)  # validates existence, truncation and size first
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 3 or img.shape[2] != 4:
        raise InputError(path, "expected an RGBA PNG cut-out (4 channels)")
    return np.ascontiguousarray(img[..., [2, 1, 0, 3]])


def load_scene_backgrounds(ws: Workspace, spec: TaskSpec, limit: int = 120) -> list[np.ndarray]:
    """Frames of empty-scene captures (``recordings/<task>/background``), if recorded."""
    out: list[np.ndarray] = []
    for ep in find_episodes(ws.episodes_dir(spec.name, "background")):
        for i in range(len(ep)):
            for cam in ep.cameras:
                out.append(ep.image(i, cam))
                if len(out) >= limit:
                    return out
    return out


def check_demonstration_episodes(ws: Workspace, spec: TaskSpec) -> None:
    """Load every learned demonstration's and success capture's episode that
    ``trajectories.json`` names (their labelled frames join the training set), so that a
    path outside the workspace or a broken episode is refused before synthesis starts.

    Raises
    ------
    InputError
        Naming ``trajectories.json`` and the entry, or the episode's own file.
    """
    traj_path = ws.extraction(spec.name) / "trajectories.json"
    if not traj_path.is_file():
        return  # load_task_sources says what to run
    traj = read_json(traj_path)
    learned = {i.name for i in spec.instances_in("learned")}
    for key in ("demos", "success"):
        entries = traj.get(key, []) if isinstance(traj, dict) else []
        for i, entry in enumerate(entries if isinstance(entries, list) else []):
            if isinstance(entry, dict) and entry.get("instance") in learned:
                try:
                    Episode.load(safe_relpath(ws.root, entry.get("episode", ""), traj_path))
                except InputError as exc:
                    if str(exc.path) == str(traj_path):
                        raise InputError(traj_path, exc.problem, f"{key}[{i}].episode") from exc
                    raise


def _check_trajectories(traj, path) -> None:
    """``trajectories.json`` has the structure the extraction writes (the fields read
    here); InputError naming the first entry that does not."""

    def fail(where: str, problem: str):
        raise InputError(path, problem, where)

    def pose(v, where: str, keys=("x", "y", "theta")) -> None:
        if v is None or v is False:
            return
        if not isinstance(v, dict):
            fail(where, "expected an object or null")
        if v.get("lost", False):
            return
        for k in keys:
            if k in v and not (is_finite_number(v[k]) and abs(v[k]) <= MAX_PIXEL):
                fail(f"{where}.{k}", f"expected a pixel position or angle, got {v[k]!r}")
        if "scale" in v and not (is_finite_number(v["scale"]) and 0 < v["scale"] <= 100):
            fail(f"{where}.scale", f"expected a scale in (0, 100], got {v['scale']!r}")

    if not isinstance(traj, dict):
        fail(None, "expected a JSON object (the extraction's trajectories)")
    if not isinstance(traj.get("cameras", []), list):
        fail("cameras", "expected a list")
    for d, demo in enumerate(_list(traj, "demos", path)):
        if not isinstance(demo, dict):
            fail(f"demos[{d}]", "expected an object")
        for f, fr in enumerate(_list(demo, "frames", path, f"demos[{d}]")):
            where = f"demos[{d}].frames[{f}]"
            if not isinstance(fr, dict) or not isinstance(fr.get("views", {}), dict):
                fail(where, "expected an object with a views object")
            if fr.get("phase") is not None and not is_finite_number(fr["phase"]):
                fail(f"{where}.phase", "expected a number or null")
            for cam, view in fr.get("views", {}).items():
                if not isinstance(view, dict):
                    fail(f"{where}.views.{cam}", "expected an object")
                for role in ("object", "target"):
                    o = view.get(role)
                    pose(o, f"{where}.views.{cam}.{role}")
                    if o and not o.get("lost", False) and not all(k in o for k in "xy"):
                        fail(f"{where}.views.{cam}.{role}", "missing x, y or theta")
                    if o and not o.get("lost", False) and "theta" not in o:
                        fail(f"{where}.views.{cam}.{role}", "missing x, y or theta")
    success = traj.get("success", [])
    if not isinstance(success, list):
        fail("success", "expected a list")
    for i, s in enumerate(success):
        frames = s.get("frames", []) if isinstance(s, dict) else None
        if not isinstance(frames, list):
            fail(f"success[{i}]", "expected an object with a list of frames")
        for f, fr in enumerate(frames):
            where = f"success[{i}].frames[{f}]"
            views = fr.get("views", {}) if isinstance(fr, dict) else None
            if not isinstance(views, dict):
                fail(where, "expected an object with a views object")
            for cam, v in views.items():
                pose(v, f"{where}.views.{cam}", ("theta",))
                c = v.get("center") if isinstance(v, dict) else None
                if c is not None and not (
                    isinstance(c, list) and len(c) == 2 and all(map(is_finite_number, c))
                ):
                    fail(f"{where}.views.{cam}.center", "expected [x, y]")


def _list(d: dict, key: str, path, where: str = "") -> list:
    v = d.get(key) if isinstance(d, dict) else None
    if not isinstance(v, list):
        raise InputError(path, "expected a list", f"{where}.{key}" if where else key)
    return v
