"""Accuracy of the extraction against the simulator's ground truth (``truth`` per frame).

This is the only module of the stage that reads ground truth, and it does so after the
estimates are made, to measure them: object image poses against ``views[cam]["object"]``,
and relative 3-D positions against the triangulated true image centres of object and
target (exact projections of the parts' labelled 3-D centres, so the triangulation is
exact; it needs no simulator import).

Errors are over the camera-frames where the truth says the object is visible; those the
estimator flagged lost count toward ``lost_fraction`` and not toward the errors.

The labelled centre and axis come from the model views' masks (the held object's visual
hull centroid, the target's mask centroid, and each mask's major axis), which differ from
the truth's (the projection of the part's full 3-D centre and axis) wherever the masks are
not the whole part: a hand covering the top of a held peg moves a mask's centroid down the
peg by a quarter of the covered length, and its hull's centroid too, less. That offset is fixed
in the part's frame, so it is measured once (``labelled_centre_offset_px``, the model
view's error) and the ``tracking_*`` errors are measured with it removed, carried along by
the true rotation and the estimated scale (and for 3-D, as displacements from frame 0):
they are the estimator's own errors, the others include the annotation's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from taskverify.geometry.angles import angular_difference, angular_distance, wrap_angle
from taskverify.geometry.triangulate import triangulate
from taskverify.tasks.spec import TaskSpec


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _median(values) -> float | None:
    return float(np.median(values)) if len(values) else None


def task_accuracy(
    demos: list[tuple[Any, dict[str, Any]]],
    success: list[tuple[Any, dict[str, Any]]],
    cameras: dict,
    spec: TaskSpec,
    frames_per_s: float,
) -> dict[str, Any] | None:
    """Medians of the errors of a task's extraction, or None when there is no truth.

    Parameters
    ----------
    demos : list of (Episode, demo entry of trajectories.json)
    success : list of (Episode, success entry of trajectories.json)
    cameras : dict name -> PinholeCamera
    spec : TaskSpec
    frames_per_s : float
        Tracking throughput (camera-frames per second), reported alongside.

    Returns
    -------
    dict or None
        ``position_px``, ``orientation_rad``, ``relative_position_mm`` (medians),
        ``lost_fraction``, ``frames_per_s``; also ``target_position_px``,
        ``position_px_p90``, ``orientation_rad_p90``, ``relative_position_mm_p90``,
        ``relative_missing_fraction`` (frames with truth but no relative position),
        ``labelled_centre_offset_px`` (model view: labelled centre vs the truth's),
        ``tracking_position_px``, ``tracking_orientation_rad``,
        ``tracking_relative_position_mm`` (the same errors without the annotation's
        offset, see the module docstring),
        ``success_box_iou`` (median), ``success_lost_fraction``, ``camera_frames``.
    """
    order = spec.symmetry_order
    period = 2 * np.pi / order
    pos, ori, tpos, rel = [], [], [], []
    offset0, track_pos, track_ori, track_rel = [], [], [], []
    n_vis = n_lost = 0
    n_rel_truth = n_rel_missing = 0
    any_truth = False
    for ep, demo in demos:
        cams = [c for c in cameras if c in demo["frames"][0]["views"]]
        cam_list = [cameras[c] for c in cams]
        truth0 = ep.truth(0)
        ref: dict[str, Any] = {}
        if truth0 and "views" in truth0:
            for cam in cams:
                t0, e0 = truth0["views"][cam]["object"], demo["frames"][0]["views"][cam]["object"]
                if t0.get("x") is None:
                    continue
                off = np.array([e0["x"] - t0["x"], e0["y"] - t0["y"]])
                offset0.append(float(np.linalg.norm(off)))
                c, s_ = np.cos(-t0["theta"]), np.sin(-t0["theta"])
                local = np.array([c * off[0] - s_ * off[1], s_ * off[0] + c * off[1]])
                ref[cam] = (local, t0["theta"], e0["theta"])
        rel0 = None
        for i, fr in enumerate(demo["frames"]):
            truth = ep.truth(i)
            if not truth or "views" not in truth:
                continue
            any_truth = True
            tv = truth["views"]
            for cam in cams:
                to = tv.get(cam, {}).get("object", {})
                eo = fr["views"][cam]["object"]
                if to.get("visible") and to.get("x") is not None:
                    n_vis += 1
                    if eo["lost"]:
                        n_lost += 1
                    else:
                        pos.append(float(np.hypot(eo["x"] - to["x"], eo["y"] - to["y"])))
                        ori.append(float(angular_distance(eo["theta"], to["theta"], order)))
                        if cam in ref:
                            local, th_t0, th_e0 = ref[cam]
                            dt = float(angular_difference(to["theta"], th_t0, order))
                            th = th_t0 + dt
                            c, s_ = np.cos(th) * eo["scale"], np.sin(th) * eo["scale"]
                            carried = np.array(
                                [c * local[0] - s_ * local[1], s_ * local[0] + c * local[1]]
                            )
                            want = np.array([to["x"], to["y"]]) + carried
                            track_pos.append(float(np.hypot(eo["x"] - want[0], eo["y"] - want[1])))
                            de = float(angular_difference(eo["theta"], th_e0, order))
                            track_ori.append(abs(float(wrap_angle(de - dt, period))))
                tt = tv.get(cam, {}).get("target", {})
                et = fr["views"][cam]["target"]
                if tt.get("visible") and tt.get("x") is not None and not et["lost"]:
                    tpos.append(float(np.hypot(et["x"] - tt["x"], et["y"] - tt["y"])))
            true_px = {}
            for role in ("object", "target"):
                px = []
                for cam in cams:
                    v = tv.get(cam, {}).get(role, {})
                    ok = v.get("x") is not None
                    px.append([v["x"], v["y"]] if ok else [np.nan, np.nan])
                true_px[role] = np.array(px, float)
            both = all(np.isfinite(true_px[r]).all(axis=1).sum() >= 2 for r in true_px)
            if both:
                n_rel_truth += 1
                true_rel = triangulate(cam_list, true_px["object"]) - triangulate(
                    cam_list, true_px["target"]
                )
                if fr["relative_position"] is None:
                    n_rel_missing += 1
                else:
                    est_rel = np.asarray(fr["relative_position"])
                    rel.append(1000.0 * float(np.linalg.norm(est_rel - true_rel)))
                    if rel0 is None:
                        rel0 = (est_rel, true_rel)
                    d = (est_rel - rel0[0]) - (true_rel - rel0[1])
                    track_rel.append(1000.0 * float(np.linalg.norm(d)))
    if not any_truth:
        return None
    ious, s_lost, s_vis = [], 0, 0
    for ep, entry in success:
        for i, fr in enumerate(entry["frames"]):
            truth = ep.truth(i)
            if not truth or "views" not in truth:
                continue
            for cam, v in fr["views"].items():
                ts = truth["views"].get(cam, {}).get("success", {})
                if not ts.get("visible") or ts.get("box") is None:
                    continue
                s_vis += 1
                if v["lost"] or v["box"] is None:
                    s_lost += 1
                else:
                    ious.append(_iou(v["box"], ts["box"]))

    def p90(v):
        return float(np.percentile(v, 90)) if len(v) else None

    return {
        "position_px": _median(pos),
        "orientation_rad": _median(ori),
        "relative_position_mm": _median(rel),
        "lost_fraction": n_lost / n_vis if n_vis else 0.0,
        "frames_per_s": float(frames_per_s),
        "target_position_px": _median(tpos),
        "position_px_p90": p90(pos),
        "orientation_rad_p90": p90(ori),
        "relative_position_mm_p90": p90(rel),
        "relative_missing_fraction": n_rel_missing / n_rel_truth if n_rel_truth else 0.0,
        "labelled_centre_offset_px": _median(offset0),
        "tracking_position_px": _median(track_pos),
        "tracking_orientation_rad": _median(track_ori),
        "tracking_relative_position_mm": _median(track_rel),
        "success_box_iou": _median(ious),
        "success_lost_fraction": s_lost / s_vis if s_vis else None,
        "camera_frames": n_vis,
    }
