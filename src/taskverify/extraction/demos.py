"""Object and target tracked through a demonstration in every camera, and triangulated:
one demo's entry of ``trajectories.json`` (the format is in :mod:`taskverify.extraction`)."""

from __future__ import annotations

import dataclasses
import time
import zlib
from collections import defaultdict
from typing import Any

import numpy as np

from taskverify.config import ExtractConfig
from taskverify.dataset import Episode
from taskverify.errors import InputError
from taskverify.extraction.cutouts import CutoutCollector, warped_mask_inside
from taskverify.extraction.features import compute_features, without_edges
from taskverify.extraction.labels import ROLES, label_masks, labelled_centres
from taskverify.extraction.model import AppearanceModel, edge_mask, learn_model
from taskverify.extraction.pose import PoseEstimate
from taskverify.extraction.settings import (
    feature_params,
    model_params,
    search_params,
    track_params,
)
from taskverify.extraction.tracking import PoseTracker
from taskverify.extraction.trajectory import (
    anchor_track,
    axis_direction,
    axis_yaw,
    phases,
    reject_jumps,
    relative_yaw,
    triangulate_track,
)
from taskverify.tasks.spec import TaskSpec


def _view(est: PoseEstimate) -> dict[str, Any]:
    return {
        "x": float(est.pose[0]),
        "y": float(est.pose[1]),
        "theta": float(est.theta),
        "scale": float(est.pose[3]),
        "score": float(est.score),
        "lost": bool(est.lost),
    }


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
    cutouts: CutoutCollector | None = None,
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
    all_masks = {cam: label_masks(ep, cam, 0) for cam in cams}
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
                m = warped_mask_inside(
                    models[(cam, role)], e.pose, (image.shape[1], image.shape[0])
                )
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
