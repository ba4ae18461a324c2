"""Validation measures computed during training (pure functions on arrays).

The evaluation stage has the paper's protocol; these are the quick numbers that tell,
while a model trains, whether it is learning: for the detector the recall at IoU 0.5, the
mean best IoU and the box-centre error; for the regressor the centre and angle errors.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torchvision.ops import box_iou

from taskverify.geometry.angles import angular_distance


def best_matches(
    gt_boxes: np.ndarray,
    gt_labels: np.ndarray,
    det_boxes: np.ndarray,
    det_labels: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """For each true box, the detection of the same class that overlaps it most.

    Parameters
    ----------
    gt_boxes : array, shape (G, 4), xyxy pixels
    gt_labels : array, shape (G,)
    det_boxes : array, shape (D, 4), xyxy pixels
    det_labels : array, shape (D,)

    Returns
    -------
    iou : array, shape (G,)
        Best IoU (0 where no detection of the class).
    index : array, shape (G,), int
        Index of that detection, -1 where none.
    """
    g, d = len(gt_boxes), len(det_boxes)
    if g == 0 or d == 0:
        return np.zeros(g), np.full(g, -1, dtype=np.int64)
    iou = box_iou(
        torch.as_tensor(np.asarray(gt_boxes, np.float64).reshape(-1, 4)),
        torch.as_tensor(np.asarray(det_boxes, np.float64).reshape(-1, 4)),
    ).numpy()
    iou = np.where(np.asarray(gt_labels)[:, None] == np.asarray(det_labels)[None, :], iou, 0.0)
    index = iou.argmax(axis=1)
    best = iou[np.arange(g), index]
    return best, np.where(best > 0, index, -1)


def detection_metrics(
    images: Sequence[dict[str, np.ndarray]],
    score_threshold: float = 0.5,
    iou_threshold: float = 0.5,
) -> dict[str, float]:
    """Recall, mean IoU, precision and centre error over images.

    Parameters
    ----------
    images : sequence of dicts
        Per image: ``gt_boxes`` (G, 4), ``gt_labels`` (G,), ``gt_centers`` (G, 2) pixels
        (NaN where unknown), ``boxes`` (D, 4), ``labels`` (D,), ``scores`` (D,).
    score_threshold : float
        Detections scoring below are ignored.
    iou_threshold : float
        A true box is found when a same-class detection overlaps it at least this much.

    Returns
    -------
    dict
        ``recall`` (share of true boxes found), ``mean_iou`` (best same-class IoU per true
        box, 0 when missed, averaged), ``precision`` (share of kept detections that overlap
        a true box of their class by ``iou_threshold``), ``center_error_px`` (distance from
        the found detections' box centres to the true centres; NaN if none), ``n_true``,
        ``n_detections``.
    """
    ious, errors, n_det, n_good = [], [], 0, 0
    for im in images:
        keep = np.asarray(im["scores"]) >= score_threshold
        boxes = np.asarray(im["boxes"], np.float64).reshape(-1, 4)[keep]
        labels = np.asarray(im["labels"])[keep]
        gt_boxes = np.asarray(im["gt_boxes"], np.float64).reshape(-1, 4)
        gt_labels = np.asarray(im["gt_labels"])
        best, index = best_matches(gt_boxes, gt_labels, boxes, labels)
        ious.append(best)
        found = best >= iou_threshold
        if found.any():
            b = boxes[index[found]]
            ctr = (b[:, :2] + b[:, 2:]) / 2
            err = np.linalg.norm(ctr - np.asarray(im["gt_centers"], np.float64)[found], axis=1)
            errors.append(err[np.isfinite(err)])
        n_det += len(boxes)
        if len(boxes):
            rev, _ = best_matches(boxes, labels, gt_boxes, gt_labels)
            n_good += int((rev >= iou_threshold).sum())
    all_iou = np.concatenate(ious) if ious else np.zeros(0)
    all_err = np.concatenate(errors) if errors else np.zeros(0)
    n_true = len(all_iou)
    return {
        "recall": float((all_iou >= iou_threshold).mean()) if n_true else float("nan"),
        "mean_iou": float(all_iou.mean()) if n_true else float("nan"),
        "precision": n_good / n_det if n_det else float("nan"),
        "center_error_px": float(all_err.mean()) if len(all_err) else float("nan"),
        "n_true": n_true,
        "n_detections": n_det,
    }


def pose_errors(
    xy_hat: np.ndarray,
    theta_hat: np.ndarray,
    xy: np.ndarray,
    theta: np.ndarray,
    orders: np.ndarray,
    boxes: np.ndarray,
) -> dict[str, float]:
    """Mean regression errors, beside the error of taking the box centre as the position.

    Parameters
    ----------
    xy_hat : array, shape (B, 2), pixels
    theta_hat : array, shape (B,), radians
    xy : array, shape (B, 2), pixels (true centres)
    theta : array, shape (B,), radians (true angles)
    orders : array, shape (B,), symmetry orders
    boxes : array, shape (B, 4), the boxes the crops came from, xyxy pixels

    Returns
    -------
    dict
        ``center_error_px``, ``box_center_error_px``, ``theta_error_rad`` (symmetry-aware).
    """
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    ctr = (boxes[:, :2] + boxes[:, 2:]) / 2
    ang = [angular_distance(a, b, int(n)) for a, b, n in zip(theta_hat, theta, orders, strict=True)]
    return {
        "center_error_px": float(np.linalg.norm(np.asarray(xy_hat) - xy, axis=1).mean()),
        "box_center_error_px": float(np.linalg.norm(ctr - xy, axis=1).mean()),
        "theta_error_rad": float(np.mean(ang)),
    }
