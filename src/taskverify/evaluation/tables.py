"""The report's tables, from ``evaluation/metrics.json``: Tables I-III and the guidance
table beside the paper's numbers (:mod:`taskverify.evaluation.paper`), the success
judgment per frame and per segment, the estimated status by true outcome, the time per
stage. Each table is ``(title, header, rows)`` of strings; the page assembly
(:mod:`taskverify.evaluation.report`) renders them as Markdown and HTML.
"""

from __future__ import annotations

import math
from typing import Any

from taskverify.evaluation import paper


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


def status_table(metrics: dict[str, Any]) -> tuple[str, list[str], list[list[str]]] | None:
    """The estimated status by true outcome over all evaluation frames, per task (None
    when ``evaluation_details`` has no status counts)."""
    details = metrics.get("evaluation_details", {})
    conf_rows = []
    for task, splits in sorted(details.items()):
        sc = splits.get("all", {}).get("status_counts", {})
        for truth_key, counts in sc.items():
            conf_rows.append(
                [task, truth_key.replace("_", " ")]
                + [str(counts.get(s, 0)) for s in ("success", "in_progress", "unknown")]
            )
    if not conf_rows:
        return None
    return (
        "Estimated status by true outcome (all evaluation frames)",
        ["task", "truth", "success", "in progress", "unknown"],
        conf_rows,
    )
