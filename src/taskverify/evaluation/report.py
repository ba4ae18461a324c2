"""The report: tables beside the paper's numbers, figures, timings (``DIR/report``).

``index.html`` and ``report.md`` with PNG figures beside them (no external resources):

* Tables I-III and the guidance table from ``evaluation/metrics.json``, each beside the
  paper's numbers (:mod:`taskverify.evaluation.paper`);
* detection and pose overlays on evaluation frames, learned and novel (the paper's Fig. 8),
  from ``evaluation/predictions.json``;
* the demonstrated relative trajectories and the learned ProMP (the paper's Fig. 5a), and
  the plan's updates during one guided trial (Fig. 5b) from its trial record;
* frames of that trial;
* the status confusion per task; the time each stage took.

Report writing is kept apart from evaluation (it only reads what evaluation wrote).
"""

from __future__ import annotations

import html
import math
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from taskverify.dataset import Episode, Workspace, read_image, read_json, write_image, write_text
from taskverify.dataset.io import safe_relpath
from taskverify.errors import InputError
from taskverify.evaluation import paper

ROLE_COLORS = {"object": (230, 60, 60), "target": (40, 140, 255), "success": (40, 200, 60)}


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def tables(metrics: dict[str, Any]) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, header, rows) of every table, measured beside the paper."""
    out = []
    rows = []
    for task, splits in sorted(metrics.get("success_f1", {}).items()):
        ref = paper.SUCCESS_F1.get(task, {})
        rows.append(
            [task]
            + [f"{_fmt(splits.get(s))} ({_fmt(ref.get(s))})" for s in ("learned", "novel", "all")]
        )
    out.append(("Table I: success F1, measured (paper)", ["task", "learned", "novel", "all"], rows))
    rows = []
    for task, splits in sorted(metrics.get("position_error_px", {}).items()):
        ref = paper.POSITION_ERROR_PX.get(task, {})
        for s in ("learned", "novel", "all"):
            m, r = splits.get(s, {}), ref.get(s, {})
            rows.append(
                [
                    task,
                    s,
                    f"{_fmt(m.get('detector'), 1)} ({_fmt(r.get('detector'), 1)})",
                    f"{_fmt(m.get('regression'), 1)} ({_fmt(r.get('regression'), 1)})",
                ]
            )
    out.append(
        (
            "Table II: object position error in pixels, measured (paper)",
            ["task", "split", "detector box centre", "detector + regression"],
            rows,
        )
    )
    rows = []
    for task, splits in sorted(metrics.get("orientation_error_rad", {}).items()):
        ref = paper.ORIENTATION_ERROR_RAD.get(task, {})
        rows.append(
            [task]
            + [
                f"{_fmt(splits.get(s))} ({_fmt(ref.get(s), 2)})"
                for s in ("learned", "novel", "all")
            ]
        )
    out.append(
        (
            "Table III: orientation error in radians, measured (paper)",
            ["task", "learned", "novel", "all"],
            rows,
        )
    )
    rows = []
    for task, conds in sorted(metrics.get("guidance", {}).items()):
        for cond, g in sorted(conds.items()):
            ref = paper.GUIDANCE.get(task, {}).get(cond)
            ref_s = f"{ref[0] / ref[1]:.0%} of {ref[1]}" if ref else "–"
            rows.append(
                [
                    task,
                    cond,
                    f"{g.get('rate', float('nan')):.0%} of {g.get('trials')}",
                    _fmt(g.get("open_loop_rate"), 2),
                    _fmt(g.get("mean_steps"), 1),
                    ref_s,
                ]
            )
    if rows:
        out.append(
            (
                "Robot guidance: closed-loop success rate (open loop, same trials)",
                ["task", "condition", "closed loop", "open loop", "mean steps", "paper"],
                rows,
            )
        )
    out += verdict_tables(metrics)
    timing = metrics.get("timing_s", {})
    if timing:
        out.append(
            ("Time per stage (seconds)", list(timing), [[f"{v:.0f}" for v in timing.values()]])
        )
    return out


def verdict_tables(metrics: dict[str, Any]) -> list[tuple[str, list[str], list[list[str]]]]:
    """The success judgment per task and split: confusion counts, precision, recall, F1,
    ROC AUC and calibration error; then the fraction judged success per segment."""
    details = metrics.get("evaluation_details", {})
    rows, seg_rows = [], []
    for task, splits in sorted(details.items()):
        for split in ("learned", "novel", "all"):
            d = splits.get(split)
            if not isinstance(d, dict):
                continue
            c = d.get("confusion", {})
            tp, fp, fn, tn = (int(c.get(k, 0)) for k in ("tp", "fp", "fn", "tn"))
            prec = tp / (tp + fp) if tp + fp else None
            rec = tp / (tp + fn) if tp + fn else None
            f1 = metrics.get("success_f1", {}).get(task, {}).get(split)
            rows.append(
                [task, split, str(tp + fp + fn + tn), str(tp), str(fp), str(fn), str(tn)]
                + [_fmt(v, 2) for v in (prec, rec, f1)]
                + [_fmt(d.get("success_auc"), 3), _fmt(d.get("calibration_error"), 3)]
            )
            if split == "all":
                for seg, v in sorted(d.get("segments", {}).items()):
                    seg_rows.append(
                        [task, seg, str(v.get("frames")), f"{v.get('judged_success', 0):.0%}"]
                    )
    out = []
    if rows:
        header = ["task", "split", "frames", "tp", "fp", "fn", "tn", "precision", "recall"]
        header += ["F1", "ROC AUC", "calibration error"]
        out.append(("Success judgment per frame", header, rows))
    if seg_rows:
        out.append(
            (
                "Frames judged success, per segment of the evaluation episodes (truth in brackets)",
                ["task", "segment", "frames", "judged success"],
                seg_rows,
            )
        )
    return out


def worst_verdicts(
    ws: Workspace, predictions: list[dict], task: str, n: int = 3
) -> np.ndarray | None:
    """Rows of (base, side) overlays: the ``n`` most confident false successes, then the
    ``n`` most confident false refusals (lowest success probability on a done frame)."""
    import cv2

    def prob(p):
        v = p.get("success_probability")
        return 0.0 if v is None else float(v)

    mine = [p for p in predictions if p["task"] == task]
    false_ok = sorted(
        (p for p in mine if p["status"] == "success" and not p["truth_success"]), key=prob
    )[::-1][:n]
    false_no = sorted(
        (p for p in mine if p["status"] != "success" and p["truth_success"]), key=prob
    )[:n]
    rows = []
    for kind, picks in (("false success", false_ok), ("false refusal", false_no)):
        for p in picks:
            ep = _episode_of(ws, p)
            truth = ep.truth(p["frame"])
            row = np.hstack([overlay(ep.image(p["frame"], c), p, c, truth) for c in ep.cameras])
            text = (
                f"{kind}: p = {prob(p):.2f}, {p.get('segment') or '?'}, "
                f"{ep.instance} frame {p['frame']}"
            )
            cv2.rectangle(row, (0, row.shape[0] - 18), (row.shape[1], row.shape[0]), (0, 0, 0), -1)
            cv2.putText(
                row,
                text,
                (4, row.shape[0] - 5),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )
            rows.append(row)
    return np.vstack(rows) if rows else None


def overlay(
    image: np.ndarray, status: dict[str, Any], camera: str, truth: dict[str, Any] | None = None
) -> np.ndarray:
    """Detections (boxes), regressed centres and angles, and the true centre (white ring)."""
    import cv2

    out = image.copy()
    for det in status.get("detections", {}).get(camera, []):
        col = ROLE_COLORS.get(det["label"], (255, 255, 0))
        x0, y0, x1, y1 = (int(round(v)) for v in det["box"])
        cv2.rectangle(out, (x0, y0), (x1, y1), col, 1)
        cv2.putText(
            out,
            f"{det['label']} {det['score']:.2f}",
            (x0, max(9, y0 - 3)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.33,
            col,
            1,
            cv2.LINE_AA,
        )
        pose = det.get("pose")
        if pose:
            cx, cy, th = pose["x"], pose["y"], pose["theta"]
            L = 0.4 * max(x1 - x0, y1 - y0)
            cv2.arrowedLine(
                out,
                (int(cx), int(cy)),
                (int(cx + L * math.cos(th)), int(cy + L * math.sin(th))),
                col,
                1,
                tipLength=0.25,
            )
            cv2.drawMarker(out, (int(round(cx)), int(round(cy))), col, cv2.MARKER_CROSS, 7, 1)
    if truth:
        o = truth.get("views", {}).get(camera, {}).get("object")
        if o and o.get("visible"):
            cv2.circle(out, (int(round(o["x"])), int(round(o["y"]))), 4, (255, 255, 255), 1)
    label = status.get("status", "")
    cv2.putText(
        out,
        f"{camera}: {label}",
        (4, 12),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.4,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
    return out


def overlay_figure(
    ws: Workspace, predictions: list[dict], task: str, per_split: int = 2
) -> np.ndarray | None:
    """Rows of (base, side) overlays: in-progress frames of learned and novel instances."""
    rows = []
    for split in ("learned", "novel"):
        cand = [
            p
            for p in predictions
            if p["task"] == task
            and p["split"] == split
            and p["status"] == "in_progress"
            and not p["truth_success"]
        ]
        step = max(1, len(cand) // max(1, per_split))
        for p in cand[::step][:per_split]:
            ep = _episode_of(ws, p)
            truth = ep.truth(p["frame"])
            rows.append(
                np.hstack([overlay(ep.image(p["frame"], c), p, c, truth) for c in ep.cameras])
            )
    return np.vstack(rows) if rows else None


def trajectory_figure(ws: Workspace, task: str, path: Path) -> bool:
    """Demonstrated relative trajectories (x-z and y-z) with the learned ProMP's mean and
    2-sigma band, like the paper's Fig. 5a."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from taskverify.motion import ProMP
    from taskverify.status.promp_fit import relative_trajectories

    traj_path = ws.extraction(task) / "trajectories.json"
    promp_path = ws.models / "promp" / f"{task}.npz"
    if not traj_path.is_file():
        return False
    trajs, _ = relative_trajectories(traj_path)
    if not trajs:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.6))
    k = np.linspace(0, 1, 100)
    promp = ProMP.load(promp_path) if promp_path.is_file() else None
    for ax, dim, name in ((axes[0], 0, "x"), (axes[1], 1, "y")):
        for t in trajs:
            ax.plot(1e3 * t[:, dim], 1e3 * t[:, 2], color="0.6", lw=1)
        if promp is not None:
            m, s = promp.mean(k), promp.std(k)
            ax.plot(1e3 * m[:, dim], 1e3 * m[:, 2], color="C0", lw=2, label="ProMP mean")
            for sign, lab in ((-1, "±2 std"), (1, None)):
                ax.plot(
                    1e3 * (m[:, dim] + sign * 2 * s[:, dim]),
                    1e3 * m[:, 2],
                    "--",
                    color="C0",
                    lw=1,
                    label=lab,
                )
        ax.set_xlabel(f"object - target, {name} (mm)")
        ax.set_ylabel("object - target, z (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    _save_figure(fig, f"{task}: demonstrated trajectories relative to the target", path)
    return True


def _save_figure(fig, title: str, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


_PREDICTION_KEYS = {
    "episode": str,
    "frame": int,
    "split": str,
    "task": str,
    "status": str,
    "truth_success": bool,
}


def shown_trial(ws: Workspace, task: str) -> tuple[str, int, Path] | None:
    """The guided trial the report shows: the first ``guidance/<task>/<condition>-trialNN``
    folder (alphabetically) holding saved frames, as ``(condition, index, folder)``."""
    root = ws.root / "guidance" / task
    if not root.is_dir():
        return None
    for folder in sorted(p for p in root.glob("*-trial*") if p.is_dir()):
        cond, _, index = folder.name.rpartition("-trial")
        if cond and index.isdigit() and any(folder.glob("step-*.png")):
            return cond, int(index), folder
    return None


def plan_updates_figure(ws: Workspace, task: str, path: Path) -> str | None:
    """How the plan changed during one guided trial, per axis over the phase (Fig. 5b).

    The learned ProMP (mean, 2-sigma band), the plan after each step (the conditioned
    mean the controller recorded, light to dark), the observed relative positions at their
    phases and, where the record has them, the true ones. Returns the trial's name, or
    None when there is no such trial record with plans.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from taskverify.control.controller import PLAN_PHASES
    from taskverify.motion import ProMP

    record, name = _planned_trial(ws, task)
    if record is None:
        return None
    steps = record["records"]
    try:  # a record edited by hand into something else is left out of the report
        steps = [r for r in steps if isinstance(r, dict)]
        plans = [np.asarray(r["plan"], float) for r in steps if isinstance(r.get("plan"), list)]
        plans = [p for p in plans if p.shape == (len(PLAN_PHASES), 3)]
        truth = np.asarray(record.get("true_relative"), float)
        truth = truth if truth.shape == (len(steps), 3) else None
        obs = [
            (float(r["phase"]), np.asarray(r["relative_position"], float).reshape(3), i)
            for i, r in enumerate(steps)
            if r.get("observation") == "used"
            and r.get("phase") is not None
            and r.get("relative_position") is not None
        ]
    except (TypeError, ValueError, KeyError, AttributeError):
        return None
    if not plans:
        return None
    promp_path = ws.models / "promp" / f"{task}.npz"
    promp = ProMP.load(promp_path) if promp_path.is_file() else None
    k = np.linspace(0, 1, 100)
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
    cmap = plt.get_cmap("viridis")
    for dim, ax in enumerate(axes):
        if promp is not None:
            m, sd = promp.mean(k)[:, dim], promp.std(k)[:, dim]
            ax.fill_between(k, 1e3 * (m - 2 * sd), 1e3 * (m + 2 * sd), color="0.85")
            ax.plot(k, 1e3 * m, color="0.4", lw=1.5, label="learned ProMP")
        for n, p in enumerate(plans):
            frac = n / max(1, len(plans) - 1)
            label = "plan after each step" if n == len(plans) - 1 else None
            ax.plot(PLAN_PHASES, 1e3 * p[:, dim], color=cmap(0.9 * frac), lw=1, label=label)
        if obs:
            ph = np.array([o[0] for o in obs])
            seen = np.array([o[1][dim] for o in obs])
            ax.plot(ph, 1e3 * seen, "o", ms=4, color="C3", label="observed")
            if truth is not None:
                true = truth[[o[2] for o in obs], dim]
                ax.plot(ph, 1e3 * true, "x", ms=5, color="k", label="true")
        ax.set_xlabel("phase k")
        ax.set_ylabel(f"object - target, {'xyz'[dim]} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    _save_figure(fig, f"{task}: the plan during guided trial {name}", path)
    return name


def _planned_trial(ws: Workspace, task: str) -> tuple[dict | None, str | None]:
    """The closed-loop trial record the plan figure draws, and its name: the shown trial
    (:func:`shown_trial`) if it planned more than once, else the first trial (conditions
    alphabetically) that did."""
    from taskverify.control.trials import read_trials

    root = ws.root / "guidance" / task
    closed = {
        jsonl.stem: [r for r in read_trials(jsonl) if r.get("mode") == "closed"]
        for jsonl in (sorted(root.glob("*.jsonl")) if root.is_dir() else [])
    }
    shown = shown_trial(ws, task)
    order = [(shown[0], shown[1])] if shown is not None else []
    order += [(c, r.get("trial")) for c, rs in closed.items() for r in rs]
    for cond, index in order:
        found = [r for r in closed.get(cond, []) if r.get("trial") == index]
        steps = found[-1].get("records") if found else None
        if (
            isinstance(index, int)
            and isinstance(steps, list)
            and sum(isinstance(x, dict) and bool(x.get("plan")) for x in steps) > 1
        ):
            return found[-1], f"{cond}-trial{index:02d}"
    return None, None


def trial_strip(ws: Workspace, task: str, n: int = 6) -> tuple[str, np.ndarray] | None:
    """Up to ``n`` evenly spaced step frames of the shown guided trial of ``task``.

    Reads ``guidance/<task>/<condition>-trialNN/step-*.png`` (both cameras side by side, as
    the trial runner saves them, see :func:`shown_trial`); each is shown at half size with
    its step number. None when no trial frames were saved.
    """
    import cv2

    shown = shown_trial(ws, task)
    if shown is None:
        return None
    folder = shown[2]
    files = sorted(folder.glob("step-*.png"))
    pick = [files[int(i)] for i in np.unique(np.linspace(0, len(files) - 1, n).round())]
    tiles = []
    for f in pick:
        img = read_image(f)
        img = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
        cv2.putText(img, f.stem, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
        tiles.append(img)
    while len(tiles) % 2:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i : i + 2]) for i in range(0, len(tiles), 2)]
    return folder.name, np.vstack(rows)


def _episode_of(ws: Workspace, p: dict[str, Any]) -> Episode:
    """The evaluation episode a prediction names, its frame index checked against it."""
    path = ws.evaluation / "predictions.json"
    ep = Episode.load(safe_relpath(ws.root, p["episode"], path))
    if p["frame"] >= len(ep):
        raise InputError(
            path, f"frame {p['frame']} of an episode of {len(ep)} frames ({p['episode']})"
        )
    return ep


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_predictions(predictions: Any, path: Path) -> None:
    """``predictions.json`` as ``evaluate`` writes it: a list of objects with the keys the
    report reads, detections with a label, a score and a box of four numbers, poses of
    three (InputError naming the entry otherwise)."""
    if not isinstance(predictions, list):
        raise InputError(path, "expected a list of predictions")
    for i, p in enumerate(predictions):
        if not isinstance(p, dict):
            raise InputError(path, "expected an object", f"[{i}]")
        for key, kind in _PREDICTION_KEYS.items():
            v = p.get(key)
            if not isinstance(v, kind) or (kind is int and isinstance(v, bool)):
                raise InputError(path, f"missing or not a {kind.__name__}", f"[{i}].{key}")
        if not 0 <= p["frame"] < 10**7:
            raise InputError(path, f"not a frame index: {p['frame']}", f"[{i}].frame")
        prob = p.get("success_probability")
        if prob is not None and not _is_number(prob):
            raise InputError(path, "not a number", f"[{i}].success_probability")
        dets = p.get("detections", {})
        if not isinstance(dets, dict):
            raise InputError(path, "expected camera -> list", f"[{i}].detections")
        for cam, items in dets.items():
            where = f"[{i}].detections.{cam}"
            if not isinstance(items, list):
                raise InputError(path, "expected a list", where)
            for j, d in enumerate(items):
                w = f"{where}[{j}]"
                if not isinstance(d, dict) or not isinstance(d.get("label"), str):
                    raise InputError(path, "expected an object with a label", w)
                if not _is_number(d.get("score")):
                    raise InputError(path, "score is not a number", f"{w}.score")
                box = d.get("box")
                if not (isinstance(box, list) and len(box) == 4 and all(map(_is_number, box))):
                    raise InputError(path, f"expected 4 numbers, got {box!r}", f"{w}.box")
                if max(abs(v) for v in box) > 1e6:
                    raise InputError(path, f"box out of any image: {box}", f"{w}.box")
                pose = d.get("pose")
                if pose is not None and not (
                    isinstance(pose, dict)
                    and all(_is_number(pose.get(k)) and abs(pose[k]) < 1e6 for k in "xy")
                    and _is_number(pose.get("theta"))
                ):
                    raise InputError(path, "expected finite x, y, theta", f"{w}.pose")


def _check_metrics(metrics: dict[str, Any], path: Path) -> None:
    """The parts of ``metrics.json`` the report's tables read have the shapes evaluate and
    guide write (InputError naming the key otherwise)."""

    def nested(value: Any, depth: int, where: str) -> None:
        # ``depth`` levels of objects, then numbers (or null)
        if depth == 0:
            if value is not None and not _is_number(value):
                raise InputError(path, f"expected a number, got {value!r}", where)
            return
        if not isinstance(value, dict):
            raise InputError(path, "expected an object", where)
        for k, v in value.items():
            if depth == 1 and isinstance(v, (str, bool, list)) and k in ("source",):
                continue
            nested(v, depth - 1, f"{where}.{k}")

    for key, depth in (
        ("success_f1", 2),
        ("position_error_px", 3),
        ("orientation_error_rad", 2),
        ("timing_s", 1),
    ):
        if key in metrics:
            nested(metrics[key], depth, key)
    for key in ("guidance", "evaluation_details", "by_success_source"):
        value = metrics.get(key, {})
        if not isinstance(value, dict) or not all(
            isinstance(v, dict) and all(isinstance(x, dict) for x in v.values())
            for v in value.values()
        ):
            raise InputError(path, "expected task -> condition or split -> object", key)
    for task, conds in metrics.get("guidance", {}).items():
        for cond, g in conds.items():
            for k in ("rate", "open_loop_rate", "mean_steps", "trials", "successes"):
                if g.get(k) is not None and not _is_number(g[k]):
                    raise InputError(
                        path, f"expected a number, got {g[k]!r}", f"guidance.{task}.{cond}.{k}"
                    )


def write_report(ws: Workspace, tasks: Sequence[str] | None = None) -> Path:
    """Write ``report/index.html`` and ``report/report.md``; returns the HTML path."""
    if not ws.metrics_json.is_file():
        raise InputError(ws.metrics_json, f"missing: run `taskverify evaluate {ws.root}` first")
    metrics = read_json(ws.metrics_json)
    if not isinstance(metrics, dict) or not isinstance(metrics.get("success_f1", {}), dict):
        raise InputError(ws.metrics_json, "not a metrics file (expected an object)")
    tasks = list(tasks or metrics.get("success_f1", {}).keys())
    _check_metrics(metrics, ws.metrics_json)
    pred_path = ws.evaluation / "predictions.json"
    predictions = read_json(pred_path) if pred_path.is_file() else []
    _check_predictions(predictions, pred_path)
    # Written into a folder beside the report and swapped in when complete, so that a
    # report that fails part-way leaves the previous one whole.
    out = ws.root / ".report.partial"
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    try:
        html_path = _write_report_into(ws, out, metrics, predictions, tasks)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    old = ws.root / ".report.old"
    if old.exists():
        shutil.rmtree(old)
    if ws.report.exists():
        os.replace(ws.report, old)
    os.replace(out, ws.report)
    shutil.rmtree(old, ignore_errors=True)
    return ws.report / html_path.name


def _write_report_into(
    ws: Workspace,
    out: Path,
    metrics: dict[str, Any],
    predictions: list[dict[str, Any]],
    tasks: list[str],
) -> Path:
    figures: list[tuple[str, str]] = []

    def figure(img: np.ndarray | None, name: str, caption: str) -> None:
        if img is not None:
            write_image(out / name, img)
            figures.append((caption, name))

    for task in tasks:
        figure(
            overlay_figure(ws, predictions, task),
            f"overlays_{task}.png",
            f"{task}: detections and regressed poses on evaluation frames "
            "(rows: learned, learned, novel, novel; white ring: true centre)",
        )
        figure(
            worst_verdicts(ws, predictions, task),
            f"verdicts_{task}.png",
            f"{task}: the most confident false successes, then the most confident false refusals",
        )
        if trajectory_figure(ws, task, out / f"trajectories_{task}.png"):
            figures.append((f"{task}: trajectories and ProMP", f"trajectories_{task}.png"))
        shown = plan_updates_figure(ws, task, out / f"plan_{task}.png")
        if shown is not None:
            figures.append(
                (
                    f"{task}: the plan's updates during guided trial {shown} (learned ProMP "
                    "grey; the plan after each step, light to dark; observed and true "
                    "relative positions)",
                    f"plan_{task}.png",
                )
            )
        strip = trial_strip(ws, task)
        if strip is not None:
            folder, img = strip
            write_image(out / f"trial_{task}.png", img)
            figures.append(
                (
                    f"{task}: one guided trial ({folder}), steps left to right and top to "
                    "bottom, both cameras",
                    f"trial_{task}.png",
                )
            )
    tabs = tables(metrics)
    details = metrics.get("evaluation_details", {})
    conf_rows = []
    for task, splits in sorted(details.items()):
        sc = splits.get("all", {}).get("status_counts", {})
        for truth_key, counts in sc.items():
            conf_rows.append(
                [task, truth_key.replace("_", " ")]
                + [str(counts.get(s, 0)) for s in ("success", "in_progress", "unknown")]
            )
    if conf_rows:
        tabs.append(
            (
                "Estimated status by true outcome (all evaluation frames)",
                ["task", "truth", "success", "in progress", "unknown"],
                conf_rows,
            )
        )
    title = f"taskverify report ({metrics.get('profile', '?')} profile)"
    tabs.insert(0, ("Run", ["what", "value"], _run_rows(ws, metrics)))
    write_text(out / "report.md", _markdown(title, tabs, figures))
    write_text(out / "index.html", _html(title, tabs, figures))
    return out / "index.html"


def _run_rows(ws: Workspace, metrics: dict[str, Any]) -> list[list[str]]:
    """Date, code version, profile and the model's thresholds, for the report's head."""
    import datetime
    import subprocess

    rows = [["date", datetime.date.today().isoformat()]]
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).parent,
            timeout=10,
            check=False,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("taskverify")
    except PackageNotFoundError:
        ver = "?"
    rows.append(["taskverify", f"{ver} ({commit})" if commit else ver])
    rows.append(["profile", str(metrics.get("profile", "?"))])
    man = ws.models / "estimator.json"
    if man.is_file():
        try:
            doc = read_json(man)
        except InputError:
            doc = {}
        if isinstance(doc, dict):
            for key in ("success_source", "success_threshold", "detection_threshold"):
                if key in doc:
                    rows.append([key.replace("_", " "), str(doc[key])])
    return rows


def _markdown(title, tabs, figures) -> str:
    lines = [f"# {title}", ""]
    for name, header, rows in tabs:
        lines += [f"## {name}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        lines.append("")
    for caption, file in figures:
        lines += [f"![{caption}]({file})", "", f"*{caption}*", ""]
    return "\n".join(lines)


def _html(title, tabs, figures) -> str:
    e = html.escape
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>{e(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;}"
        "table{border-collapse:collapse;margin-bottom:1.5em}"
        "td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}"
        "th{background:#eee}td:first-child{text-align:left}"
        "figure{margin:1em 0}img{max-width:100%}</style></head><body>",
        f"<h1>{e(title)}</h1>",
    ]
    for name, header, rows in tabs:
        parts.append(
            f"<h2>{e(name)}</h2><table><tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr>"
        )
        parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows]
        parts.append("</table>")
    for caption, file in figures:
        parts.append(
            f"<figure><img src='{e(file)}' alt='{e(caption)}'>"
            f"<figcaption>{e(caption)}</figcaption></figure>"
        )
    parts.append("</body></html>")
    return "\n".join(parts)
