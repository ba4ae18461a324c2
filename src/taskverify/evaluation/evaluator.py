"""The status evaluator: ``reset / process / evaluate`` over held-out frames.

Per frame it compares the estimator's :class:`TaskStatus` with the recorded ground truth:

* Table I: per-frame success (status ``success``) vs the true success flag, F1 per split.
* Table II: for frames that are truly not a success, per camera where the object is visible
  (visible fraction >= ``MIN_VISIBLE``), the image-plane distance of the object's centre from
  the truth, for the detector's box centre and for the regressed centre. A frame where the
  estimator did not localise the object there (no detection, or a false success) is counted in
  ``localised_fraction`` and left out of the means, as in the paper's Table II.
* Table III: the regressed orientation's symmetry-aware error on the same objects.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np

from taskverify.evaluation.metrics import (
    calibration_error,
    confusion,
    f1_score,
    mean_angular_error,
    mean_position_error,
    roc_auc,
)
from taskverify.tasks import TaskSpec
from taskverify.types import Status, TaskStatus

MIN_VISIBLE = 0.5
SPLITS = ("learned", "novel")


class StatusEvaluator:
    """Accumulates (status, truth) pairs per task and split; :meth:`evaluate` gives tables."""

    def __init__(self, specs: dict[str, TaskSpec]):
        self.specs = specs
        self.reset()

    def reset(self) -> None:
        self._succ: dict[tuple[str, str], list[tuple[bool, bool]]] = defaultdict(list)
        self._pos: dict[tuple[str, str], list[tuple]] = defaultdict(list)
        self._missed: dict[tuple[str, str], int] = defaultdict(int)
        self._status: dict[tuple[str, str], list[tuple[str, bool]]] = defaultdict(list)
        # (success probability or None, truth, judged success, segment or None)
        self._prob: dict[tuple[str, str], list[tuple]] = defaultdict(list)

    def process(
        self,
        task: str,
        split: str,
        truth: dict[str, Any],
        status: TaskStatus,
        segment: str | None = None,
    ) -> None:
        """Add one frame: its ground truth (episode.json ``truth``), the estimate and,
        where the recording names it, the frame's segment (``hover``, ``hold``, ...)."""
        true_success = bool(truth["success"])
        predicted = status.status is Status.SUCCESS
        prob = getattr(status, "success_probability", None)
        self._prob[(task, split)].append((prob, true_success, predicted, segment))
        self._succ[(task, split)].append((predicted, true_success))
        self._status[(task, split)].append((str(status.status), true_success))
        if true_success:
            return
        for cam, view in truth.get("views", {}).items():
            o = view.get("object") or {}
            if not o.get("visible") or o.get("visible_fraction", 1.0) < MIN_VISIBLE:
                continue
            pose = status.object_pose.get(cam) if not predicted else None
            det = next(
                (
                    d
                    for d in status.detections.get(cam, [])
                    if d.label == "object" and d.pose is not None
                ),
                None,
            )
            if pose is None or det is None:
                self._missed[(task, split)] += 1
                continue
            self._pos[(task, split)].append(
                (det.center, pose.xy, pose.theta, np.array([o["x"], o["y"]]), o["theta"])
            )

    def evaluate(self) -> dict[str, dict]:
        """``{"success_f1", "position_error_px", "orientation_error_rad", "details"}``."""
        f1: dict[str, dict] = {}
        pos: dict[str, dict] = {}
        ori: dict[str, dict] = {}
        details: dict[str, dict] = {}
        for task in sorted({t for t, _ in self._succ}):
            order = self.specs[task].symmetry_order
            f1[task], pos[task], ori[task], details[task] = {}, {}, {}, {}
            for split in (*SPLITS, "all"):
                keys = [(task, s) for s in SPLITS] if split == "all" else [(task, split)]
                pairs = [p for k in keys for p in self._succ.get(k, [])]
                if not pairs:
                    continue
                pr, tr = np.array(pairs, bool).T
                f1[task][split] = f1_score(pr, tr)
                rows = [r for k in keys for r in self._pos.get(k, [])]
                missed = sum(self._missed.get(k, 0) for k in keys)
                if rows:
                    box_c = np.array([r[0] for r in rows])
                    reg_c = np.array([r[1] for r in rows])
                    truth_c = np.array([r[3] for r in rows])
                    pos[task][split] = {
                        "detector": mean_position_error(box_c, truth_c),
                        "regression": mean_position_error(reg_c, truth_c),
                    }
                    ori[task][split] = mean_angular_error(
                        [r[2] for r in rows], [r[4] for r in rows], order
                    )
                statuses = [s for k in keys for s in self._status.get(k, [])]
                probs = [p for k in keys for p in self._prob.get(k, [])]
                details[task][split] = {
                    **_judgment(probs),
                    "frames": len(pairs),
                    "true_success_fraction": float(np.mean(tr)),
                    "confusion": confusion(pr, tr),
                    "status_counts": _status_matrix(statuses),
                    "objects_evaluated": len(rows),
                    "localised_fraction": len(rows) / max(1, len(rows) + missed),
                }
        return {
            "success_f1": f1,
            "position_error_px": pos,
            "orientation_error_rad": ori,
            "details": details,
        }


def _judgment(rows: list[tuple]) -> dict[str, Any]:
    """ROC AUC and calibration error of the success probability (a frame judged nothing
    counts as 0), and per segment the frames and the fraction judged success."""
    if not rows:
        return {}
    p = np.array([0.0 if r[0] is None else r[0] for r in rows], float)
    t = np.array([r[1] for r in rows], bool)
    segments: dict[str, list[bool]] = defaultdict(list)
    for _, truth, judged, seg in rows:
        if seg is not None:
            segments[f"{seg} ({'success' if truth else 'not'})"].append(judged)
    auc = roc_auc(p, t)
    return {
        "success_auc": None if np.isnan(auc) else auc,
        "calibration_error": calibration_error(p, t),
        "unjudged_fraction": float(np.mean([r[0] is None for r in rows])),
        "segments": {
            s: {"frames": len(v), "judged_success": float(np.mean(v))}
            for s, v in sorted(segments.items())
        },
    }


def _status_matrix(rows: list[tuple[str, bool]]) -> dict[str, dict[str, int]]:
    """Estimated status counts for truly successful and truly unsuccessful frames."""
    out = {"true_success": defaultdict(int), "true_not_success": defaultdict(int)}
    for status, truth in rows:
        out["true_success" if truth else "true_not_success"][status] += 1
    return {k: dict(v) for k, v in out.items()}
