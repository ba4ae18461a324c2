"""``extract_task``: appearance models, tracking, trajectories and cut-outs for one task.

Reads ``DIR/recordings/<task>/`` and writes ``DIR/extraction/<task>/`` (the format is in
:mod:`taskverify.extraction`). The only labels it reads are the user's annotation: the
label mask of frame 0 of each demonstration (object, target) and of the first frame of
the first success capture of each instance (their union, the completed assembly). Ground
truth is read by :mod:`taskverify.extraction.accuracy` alone, after the estimates are made.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
import zlib
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from taskverify.config import Config, ExtractConfig, config_hash
from taskverify.dataset import Episode, Workspace, find_episodes, read_cameras, write_json
from taskverify.errors import InputError
from taskverify.extraction.accuracy import task_accuracy
from taskverify.extraction.cutouts import cut_out, mask_box, write_rgba
from taskverify.extraction.features import FeatureParams, compute_features, without_edges
from taskverify.extraction.model import AppearanceModel, ModelParams, edge_mask, learn_model
from taskverify.extraction.pose import PoseEstimate, SearchParams, estimate_pose
from taskverify.extraction.tracking import PoseTracker, TrackParams
from taskverify.extraction.trajectory import (
    anchor_track,
    axis_direction,
    axis_yaw,
    phases,
    reject_jumps,
    relative_yaw,
    triangulate_track,
)
from taskverify.geometry.hull import hull_centroid
from taskverify.tasks.spec import TaskSpec, load_task

ROLES = ("object", "target")


# ---------------------------------------------------------------------------- settings
def feature_params(cfg: ExtractConfig) -> FeatureParams:
    return FeatureParams(canny_low=cfg.canny_low, canny_high=cfg.canny_high)


def model_params(cfg: ExtractConfig) -> ModelParams:
    return ModelParams(
        edge_points=cfg.edge_points,
        gradient_points=cfg.gradient_points,
        color_points=cfg.color_points,
        min_edge_points=cfg.min_edge_points,
    )


def search_params(cfg: ExtractConfig) -> SearchParams:
    return SearchParams(particles=cfg.particles, proposals=cfg.proposals, scales=cfg.scales)


def track_params(cfg: ExtractConfig, role: str) -> TrackParams:
    """Tracker settings; the target, still during a demonstration, diffuses less."""
    m = cfg.motion_px if role == "object" else cfg.target_motion_px
    return TrackParams(
        reseed_fraction=cfg.reseed_fraction,
        lost_score=cfg.lost_score,
        motion=(m, 0.04 * m / 3.0, 0.015 * m / 3.0, 0.02 * m / 3.0, 0.02 * m / 3.0),
        prior_weight=cfg.prior_weight,
        search_radius_px=cfg.search_radius_px if role == "object" else 2.0 * m + 4.0,
    )


# ---------------------------------------------------------------------------- helpers
_QUIET = False  # set in worker processes of extract_tasks: no progress bars of their own


def _progress(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, disable=_QUIET or not sys.stderr.isatty(), leave=False)


def _label_masks(ep: Episode, camera: str, index: int = 0) -> dict[str, np.ndarray]:
    """The annotation of one frame: role -> bool mask (object, target)."""
    mask = ep.mask(index, camera)
    if mask is None:
        raise InputError(
            ep.path,
            f"frame {index} has no mask for camera {camera!r}: the model view needs the "
            "parts' masks (draw them, or use taskverify.extraction.mask_from_box)",
            f"frames[{index}].masks.{camera}",
        )
    labels = ep.meta.get("mask_labels") or {"object": 1, "target": 2}
    out = {}
    for role in ROLES:
        if role not in labels:
            raise InputError(ep.path, f"no label value for {role!r}", "mask_labels")
        out[role] = mask == int(labels[role])
    return out


def labelled_centres(
    cameras: dict, masks: dict[str, dict[str, np.ndarray]], cfg: ExtractConfig
) -> dict[tuple[str, str], np.ndarray]:
    """The held object's labelled centre in each model view, ``(camera, "object") -> (x, y)``.

    With ``cfg.labelled_centre == "hull"``: the projection of the centroid of the object's
    visual hull in all the cameras (:func:`taskverify.geometry.hull.hull_centroid`), one
    3-D point of the part for every camera. The hand hides part of the held object and
    each camera sees other faces of it, so its mask centroids are images of different
    points of it, and the cameras' rays through them do not meet.

    Parameters
    ----------
    cameras : dict name -> PinholeCamera
    masks : dict camera -> {"object": (H, W) bool, "target": (H, W) bool}
        The parts' label masks in each camera's model view.
    cfg : ExtractConfig

    Returns
    -------
    dict (camera, role) -> array (2,), pixels
        Absent (each mask's own centroid, the default of :func:`learn_model`, is used) for
        the target, which rests whole in view, for ``"mask"``, and where the masks carve no
        hull or its centre falls outside an image.
    """
    cams = list(masks)
    views = [cameras[c] for c in cams]
    points: dict[str, np.ndarray | None] = {}
    if cfg.labelled_centre == "hull":
        points["object"] = hull_centroid(views, [masks[c]["object"] for c in cams])
    out = {}
    for role, X in points.items():
        if X is None:
            continue
        uv = {c: np.asarray(cameras[c].project(X), float) for c in cams}
        if all(np.all(np.isfinite(p)) and cameras[c].in_image(p) for c, p in uv.items()):
            out.update({(c, role): p for c, p in uv.items()})
    return out


def _view(est: PoseEstimate) -> dict[str, Any]:
    return {
        "x": float(est.pose[0]),
        "y": float(est.pose[1]),
        "theta": float(est.theta),
        "scale": float(est.pose[3]),
        "score": float(est.score),
        "lost": bool(est.lost),
    }


class _Cutouts:
    """Collects cut-outs and numbers them per instance, camera and role."""

    def __init__(self, folder: Path, workspace: Workspace):
        self.folder = folder
        self.workspace = workspace
        self.entries: list[dict[str, Any]] = []
        self.count: dict[tuple[str, str, str], int] = defaultdict(int)

    def add(
        self,
        instance: str,
        camera: str,
        role: str,
        image: np.ndarray,
        mask: np.ndarray,
        center,
        theta: float,
        episode: Episode,
        frame: int,
    ) -> None:
        key = (instance, camera, role)
        n = self.count[key]
        rel = f"cutouts/{instance}/{camera}_{role}_{n}.png"
        rgb, alpha, box, c = cut_out(image, mask, center)
        write_rgba(self.folder / rel, rgb, alpha)
        self.count[key] = n + 1
        self.entries.append(
            {
                "instance": instance,
                "camera": camera,
                "role": role,
                "file": rel,
                "center": c,
                "theta": float(theta),
                "source": {"episode": _rel(episode.root, self.workspace.root), "frame": frame},
                "box": box,
            }
        )


def _rel(path: Path, root: Path) -> str:
    return Path(os.path.relpath(path, root)).as_posix()


def _warped_mask_ok(model: AppearanceModel, pose: np.ndarray, size) -> np.ndarray | None:
    """The model mask at ``pose``, or None if a part of it would fall outside the image."""
    m = model.warped_mask(pose, size)
    expected = model.mask.sum() * float(pose[3]) ** 2
    if m.sum() < 0.95 * expected:
        return None
    return m


# ---------------------------------------------------------------------------- demos
class PartsTracker:
    """Object and target of one camera tracked together, frame by frame.

    The target is tracked first; where it is found, its edges are explained away
    (:func:`~taskverify.extraction.features.without_edges`) before the object is tracked,
    so that a peg's hidden bottom is not matched to the hole's rim. The target rests
    during a demonstration, so it gets half the particles and less diffusion.

    Parameters
    ----------
    models : dict role -> AppearanceModel
        ``"object"`` and ``"target"``, learned in this camera's model view.
    cfg : ExtractConfig
    rng : numpy Generator
    """

    def __init__(
        self, models: dict[str, AppearanceModel], cfg: ExtractConfig, rng: np.random.Generator
    ):
        sp = search_params(cfg)
        sp_target = dataclasses.replace(sp, particles=max(32, sp.particles // 2))
        self.models = models
        self.trackers = {
            r: PoseTracker(models[r], sp if r == "object" else sp_target, track_params(cfg, r), rng)
            for r in ROLES
        }

    def update(self, feats, explain: bool = True) -> dict[str, PoseEstimate]:
        """Estimates of ``{"target", "object"}`` in the next frame's features.

        ``explain``: remove the found target's edges before the object is tracked (False
        for the model view, frame 0, whose features the models were learned from).
        """
        ests = {"target": self.trackers["target"].update(feats)}
        if explain and not ests["target"].lost:
            known = edge_mask(
                self.models["target"], ests["target"].pose, (feats.width, feats.height)
            )
            feats = without_edges(feats, known)
        ests["object"] = self.trackers["object"].update(feats)
        return ests


def extract_demo(
    ep: Episode,
    cameras: dict,
    spec: TaskSpec,
    cfg: ExtractConfig,
    cutouts: _Cutouts | None = None,
    progress=None,
) -> tuple[dict[str, Any], dict[str, float]]:
    """Track object and target through one demonstration, in every camera; triangulate.

    Parameters
    ----------
    ep : Episode
        A demonstration with the parts' masks in frame 0 (the model view).
    cameras : dict name -> PinholeCamera
        The recording's calibration.
    spec : TaskSpec
    cfg : ExtractConfig
    cutouts : optional
        Where model-view and confidently tracked cut-outs are collected.

    Returns
    -------
    demo : dict
        The demo's entry of ``trajectories.json``.
    timing : dict
        ``{"camera_frames": n, "seconds": s}`` of the tracking (features included).
    """
    cams = [c for c in ep.cameras if c in cameras]
    if len(cams) < 2:
        raise InputError(ep.path, f"need two calibrated cameras, have {cams}", "cameras")
    order = spec.symmetry_order
    fp, mp = feature_params(cfg), model_params(cfg)
    rng = np.random.default_rng([cfg.seed, zlib.crc32(ep.root.name.encode())])
    T = len(ep)
    if T == 0:
        raise InputError(ep.path, "episode has no frames", "frames")
    views: list[dict[str, Any]] = [{} for _ in range(T)]
    pixels = {r: np.full((len(cams), T, 2), np.nan) for r in ROLES}
    poses = {r: np.full((len(cams), T, 6), np.nan) for r in ROLES}
    thetas = {r: np.full((len(cams), T), np.nan) for r in ROLES}
    confident: dict[tuple[str, str], list[tuple[int, PoseEstimate]]] = defaultdict(list)
    models: dict[tuple[str, str], AppearanceModel] = {}
    all_masks = {cam: _label_masks(ep, cam, 0) for cam in cams}
    centres = labelled_centres(cameras, all_masks, cfg)
    trackers: dict[str, PartsTracker] = {}
    feats0 = {}
    seconds = 0.0  # of tracking, features included

    def start(cam: str) -> None:
        """Learn the camera's models in its model view; its tracker."""
        nonlocal seconds
        image0 = ep.image(0, cam)
        masks = all_masks[cam]
        t0 = time.perf_counter()
        f0 = feats0[cam] = compute_features(image0, fp)
        for role in ROLES:
            try:
                model = learn_model(
                    image0,
                    masks[role],
                    order,
                    mp,
                    fp,
                    rng,
                    features=f0,
                    center=centres.get((cam, role)),
                )
            except InputError as exc:
                raise InputError(
                    ep.path, f"{role} in camera {cam!r}, frame 0: {exc.problem}", "masks"
                ) from exc
            models[(cam, role)] = model
            if cutouts is not None:
                cutouts.add(
                    ep.instance, cam, role, image0, masks[role], model.center, model.theta0, ep, 0
                )
        trackers[cam] = PartsTracker({r: models[(cam, r)] for r in ROLES}, cfg, rng)
        seconds += time.perf_counter() - t0

    def track(i: int, ci: int, cam: str) -> None:
        """Frame ``i`` in camera ``cam`` (index ``ci``)."""
        nonlocal seconds
        t0 = time.perf_counter()
        feats = feats0[cam] if i == 0 else compute_features(ep.image(i, cam), fp)
        ests = trackers[cam].update(feats, explain=i > 0)
        seconds += time.perf_counter() - t0
        views[i][cam] = {role: _view(e) for role, e in ests.items()}
        for role, e in ests.items():
            if not e.lost:
                pixels[role][ci, i] = e.pose[:2]
                poses[role][ci, i] = e.pose
                thetas[role][ci, i] = e.theta
                if i > 0 and e.score >= cfg.cutout_min_score:
                    confident[(cam, role)].append((i, e))
        if progress is not None:
            progress.update(1)

    cam_list = [cameras[c] for c in cams]
    # each camera on its own, one after the other
    for ci, cam in enumerate(cams):
        start(cam)
        for i in range(T):
            track(i, ci, cam)
    if cutouts is not None:
        for (cam, role), found in confident.items():
            pick = np.linspace(0, len(found) - 1, min(cfg.cutouts_per_demo, len(found)))
            for j in np.unique(np.round(pick).astype(int)):
                i, e = found[j]
                image = ep.image(i, cam)
                m = _warped_mask_ok(models[(cam, role)], e.pose, (image.shape[1], image.shape[0]))
                if m is not None:
                    cutouts.add(ep.instance, cam, role, image, m, e.pose[:2], e.theta, ep, i)

    pos = {}
    for role in ROLES:
        anchor = anchor_track(cam_list, [models[(c, role)] for c in cams], poses[role])
        p, _ = triangulate_track(cam_list, anchor, cfg.max_reprojection_px)
        pos[role] = reject_jumps(p, cfg.max_jump_m)
    k = phases([fr["time"] for fr in ep.frames])
    frames = []
    for i, fr in enumerate(ep.frames):
        o, t = pos["object"][i], pos["target"][i]
        ok_o, ok_t = bool(np.all(np.isfinite(o))), bool(np.all(np.isfinite(t)))
        yaws = {}
        for role in ROLES:
            d = axis_direction(cam_list, pixels[role][:, i], thetas[role][:, i])
            yaws[role] = axis_yaw(d)
        frames.append(
            {
                "index": int(fr.get("index", i)),
                "time": float(fr["time"]),
                "phase": float(k[i]),
                "views": views[i],
                "object_position": o.tolist() if ok_o else None,
                "target_position": t.tolist() if ok_t else None,
                "relative_position": (o - t).tolist() if ok_o and ok_t else None,
                "relative_yaw": relative_yaw(yaws["object"], yaws["target"], order),
            }
        )
    demo = {"episode": None, "instance": ep.instance, "frames": frames}
    return demo, {"camera_frames": T * len(cams), "seconds": seconds}


# ---------------------------------------------------------------------------- success
def extract_success(
    episodes: list[Episode],
    cameras: dict,
    spec: TaskSpec,
    cfg: ExtractConfig,
    cutouts: _Cutouts | None = None,
    progress=None,
) -> list[dict[str, Any]]:
    """Locate the completed assembly in every success capture of one instance.

    The appearance model of the assembly (per camera) is learned from the first frame of
    the first capture, with the union of the object and target masks as its mask; every
    frame of every capture is then searched over the whole image.

    Parameters
    ----------
    episodes : list of Episode
        The success captures of one instance; the first frame of the first carries the
        object and target masks.
    cameras : dict name -> PinholeCamera
    spec : TaskSpec
    cfg : ExtractConfig
    cutouts : optional
        Where the assembly's cut-outs (the model view, confidently found frames) go.
    progress : tqdm-like, optional
        Updated once per camera-frame.

    Returns
    -------
    list of dict
        One ``trajectories.json`` ``success`` entry per capture (with ``"_ep"``, its
        Episode, for the caller to turn into a path).

    Raises
    ------
    InputError
        A missing or unusable mask in the model view.
    """
    if not episodes:
        return []
    first = episodes[0]
    cams = [c for c in first.cameras if c in cameras]
    fp, mp, sp = feature_params(cfg), model_params(cfg), search_params(cfg)
    rng = np.random.default_rng([cfg.seed, zlib.crc32(b"success/" + first.instance.encode())])
    order = spec.symmetry_order
    models = {}
    for cam in cams:
        image0 = first.image(0, cam)
        masks = _label_masks(first, cam, 0)
        union = masks["object"] | masks["target"]
        try:
            models[cam] = learn_model(image0, union, order, mp, fp, rng)
        except InputError as exc:
            raise InputError(
                first.path, f"success assembly in camera {cam!r}: {exc.problem}", "masks"
            ) from exc
        if cutouts is not None:
            cutouts.add(
                first.instance,
                cam,
                "success",
                image0,
                union,
                models[cam].center,
                models[cam].theta0,
                first,
                0,
            )
    out = []
    budget = cfg.cutouts_per_demo
    for ep in episodes:
        frames = []
        for i in range(len(ep)):
            v = {}
            for cam in cams:
                image = ep.image(i, cam)
                model = models[cam]
                est = estimate_pose(model, compute_features(image, fp), sp, rng, cfg.lost_score)
                m = model.warped_mask(est.pose, (image.shape[1], image.shape[0]))
                v[cam] = {
                    "box": mask_box(m),
                    "center": [float(est.pose[0]), float(est.pose[1])],
                    "theta": float(est.theta),
                    "score": float(est.score),
                    "lost": bool(est.lost or not m.any()),
                }
                if (
                    cutouts is not None
                    and budget > 0
                    and (ep is not first or i > 0)
                    and est.score >= cfg.cutout_min_score
                ):
                    mm = _warped_mask_ok(model, est.pose, (image.shape[1], image.shape[0]))
                    if mm is not None and cutouts.count[(ep.instance, cam, "success")] <= budget:
                        cutouts.add(
                            ep.instance, cam, "success", image, mm, est.pose[:2], est.theta, ep, i
                        )
                if progress is not None:
                    progress.update(1)
            frames.append({"index": int(ep.frames[i].get("index", i)), "views": v})
        out.append({"episode": None, "instance": ep.instance, "frames": frames, "_ep": ep})
    return out


# ---------------------------------------------------------------------------- task
def extract_task(workspace, spec, cfg) -> dict[str, Any]:
    """Run the extraction stage for one task (resumable).

    Parameters
    ----------
    workspace : Workspace or path
    spec : TaskSpec, or a built-in task name / spec path
    cfg : Config or ExtractConfig

    Returns
    -------
    dict
        ``{"task", "folder", "trajectories", "cutouts", "accuracy" (dict or None),
        "skipped" (bool), "demos", "success_captures", "frames_per_s"}``.

    Raises
    ------
    InputError
        No recordings for the task, a missing calibration or a missing model-view mask.
    """
    ws = workspace if isinstance(workspace, Workspace) else Workspace(workspace)
    spec = spec if isinstance(spec, TaskSpec) else load_task(spec)
    ecfg = cfg.extract if isinstance(cfg, Config) else cfg
    if not isinstance(ecfg, ExtractConfig):
        raise TypeError(f"cfg must be a Config or ExtractConfig, got {type(cfg).__name__}")
    task = spec.name
    folder = ws.extraction(task)
    h = config_hash(ecfg)
    traj_path = folder / "trajectories.json"
    acc_path = folder / "accuracy.json"
    summary = {
        "task": task,
        "folder": str(folder),
        "trajectories": str(traj_path),
        "cutouts": str(folder / "cutouts.json"),
    }
    if ws.is_done("extraction", h, key=task) and traj_path.is_file():
        from taskverify.dataset import read_json

        acc = read_json(acc_path).get(task) if acc_path.is_file() else None
        return {**summary, "accuracy": acc, "skipped": True}

    demos = find_episodes(ws.episodes_dir(task, "demo"))
    if not demos:
        raise InputError(
            ws.episodes_dir(task, "demo"),
            f"no demonstration episodes for task {task!r} (run `taskverify record` first)",
        )
    cameras = read_cameras(ws.cameras_json(task))
    successes = find_episodes(ws.episodes_dir(task, "success"))
    cutouts = _Cutouts(folder, ws)
    total = sum(len(e) * len(e.cameras) for e in demos + successes)
    demo_entries, timings = [], []
    with _progress(total, f"extract {task}") as bar:
        for ep in demos:
            d, tm = extract_demo(ep, cameras, spec, ecfg, cutouts, bar)
            d["episode"] = _rel(ep.root, ws.root)
            demo_entries.append((ep, d))
            timings.append(tm)
        by_instance: dict[str, list[Episode]] = defaultdict(list)
        for ep in successes:
            by_instance[ep.instance].append(ep)
        success_entries = []
        for inst in sorted(by_instance):
            for s in extract_success(by_instance[inst], cameras, spec, ecfg, cutouts, bar):
                ep = s.pop("_ep")
                s["episode"] = _rel(ep.root, ws.root)
                success_entries.append((ep, s))
    frames = sum(t["camera_frames"] for t in timings)
    secs = sum(t["seconds"] for t in timings)
    fps = frames / secs if secs > 0 else 0.0
    doc = {
        "task": task,
        "symmetry_order": spec.symmetry_order,
        "cameras": sorted({c for ep in demos for c in ep.cameras if c in cameras}),
        "demos": [d for _, d in demo_entries],
        "success": [s for _, s in success_entries],
    }
    write_json(folder / "cutouts.json", cutouts.entries)
    write_json(traj_path, doc)
    acc = task_accuracy(demo_entries, success_entries, cameras, spec, fps)
    if acc is not None:
        write_json(acc_path, {task: acc})
    ws.mark_done("extraction", h, key=task, config=dataclasses.asdict(ecfg))
    return {
        **summary,
        "accuracy": acc,
        "skipped": False,
        "demos": len(demo_entries),
        "success_captures": len(success_entries),
        "frames_per_s": fps,
    }


# ---------------------------------------------------------------------------- tasks
def _init_worker() -> None:
    global _QUIET
    _QUIET = True
    import cv2

    cv2.setNumThreads(1)  # one process per core: no second OpenCV pool on top


def _extract_one(root: str, spec: TaskSpec, cfg) -> dict[str, Any]:
    return extract_task(Workspace(root), spec, cfg)


def extract_tasks(workspace, specs, cfg, workers: int = 2) -> list[dict[str, Any]]:
    """:func:`extract_task` for each of ``specs``, the tasks in up to ``workers`` processes.

    Tasks are independent (own folder, own seeded generators per episode), so the results
    are those of running them one after another.

    Parameters
    ----------
    workspace : Workspace or path
    specs : sequence of TaskSpec, built-in task names or spec paths
    cfg : Config or ExtractConfig
    workers : int
        Processes; 1 (or a single task) runs in this process.

    Returns
    -------
    list of dict
        :func:`extract_task`'s result per task, in the order of ``specs``.

    Raises
    ------
    InputError
        As :func:`extract_task` raised it for any task.
    """
    ws = workspace if isinstance(workspace, Workspace) else Workspace(workspace)
    specs = [s if isinstance(s, TaskSpec) else load_task(s) for s in specs]
    if workers <= 1 or len(specs) <= 1:
        return [extract_task(ws, s, cfg) for s in specs]
    return in_processes(_extract_one, [(str(ws.root), s, cfg) for s in specs], workers)


def in_processes(fn, args: list[tuple], workers: int, initializer=_init_worker) -> list:
    """``[fn(*a) for a in args]``, in up to ``workers`` worker processes; an exception of
    any call is raised here.

    Forkserver, not fork: a child forked from a process whose OpenCV thread pool has run
    can deadlock (as for synthesis). The pool is closed and joined, so the workers exit on
    their own: the ``terminate()`` of leaving a pool's ``with`` block kills them before
    their finalizers run, and the semaphore tqdm makes in every process that uses it was
    then reported leaked at shutdown (resource_tracker's warning).
    """
    import multiprocessing as mp

    ctx = mp.get_context("forkserver" if os.name == "posix" else "spawn")
    with ctx.Pool(min(workers, len(args)), initializer=initializer) as pool:
        jobs = [pool.apply_async(fn, a) for a in args]
        results = [j.get() for j in jobs]
        pool.close()
        pool.join()
    return results
