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

Report writing is kept apart from evaluation (it only reads what evaluation wrote). This
module checks what it reads and assembles the page; the tables are built by
:mod:`taskverify.evaluation.tables`, the figures drawn by
:mod:`taskverify.evaluation.figures`.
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

from taskverify.dataset import Workspace, read_json, write_image, write_text
from taskverify.errors import InputError
from taskverify.evaluation.figures import (
    overlay_figure,
    plan_updates_figure,
    trajectory_figure,
    trial_strip,
    worst_verdicts,
)
from taskverify.evaluation.tables import status_table, tables

_PREDICTION_KEYS = {
    "episode": str,
    "frame": int,
    "split": str,
    "task": str,
    "status": str,
    "truth_success": bool,
}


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
    status = status_table(metrics)
    if status is not None:
        tabs.append(status)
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
