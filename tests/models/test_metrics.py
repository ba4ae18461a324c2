import math

import numpy as np
import pytest

from taskverify.models.metrics import best_matches, detection_metrics, pose_errors


def test_best_matches_same_class_only():
    gt = np.array([[0, 0, 10, 10], [20, 20, 30, 30]], float)
    det = np.array([[0, 0, 10, 5], [20, 20, 30, 30], [0, 0, 10, 10]], float)
    iou, index = best_matches(gt, np.array([1, 2]), det, np.array([1, 2, 3]))
    # The exact box of gt 0 has class 3, so its best same-class match is the half box.
    np.testing.assert_allclose(iou, [0.5, 1.0])
    np.testing.assert_array_equal(index, [0, 1])
    iou, index = best_matches(gt, np.array([1, 2]), np.zeros((0, 4)), np.zeros(0))
    np.testing.assert_array_equal(index, [-1, -1])


def test_detection_metrics_hand_computed():
    images = [
        {  # one object found exactly (centre 2 px off the box centre), one missed
            "gt_boxes": np.array([[0, 0, 10, 10], [20, 20, 30, 30]], float),
            "gt_labels": np.array([1, 1]),
            "gt_centers": np.array([[5, 7], [25, 25]], float),
            "boxes": np.array([[0, 0, 10, 10], [40, 40, 50, 50], [20, 20, 30, 30]], float),
            "labels": np.array([1, 1, 1]),
            "scores": np.array([0.9, 0.8, 0.1]),  # the last scores below the threshold
        },
        {  # nothing to find, nothing found
            "gt_boxes": np.zeros((0, 4)),
            "gt_labels": np.zeros(0, int),
            "gt_centers": np.zeros((0, 2)),
            "boxes": np.zeros((0, 4)),
            "labels": np.zeros(0, int),
            "scores": np.zeros(0),
        },
    ]
    m = detection_metrics(images, score_threshold=0.5)
    assert m["recall"] == pytest.approx(0.5)
    assert m["mean_iou"] == pytest.approx(0.5)  # (1 + 0) / 2
    assert m["precision"] == pytest.approx(0.5)  # one of the two kept detections is right
    assert m["center_error_px"] == pytest.approx(2.0)
    assert (m["n_true"], m["n_detections"]) == (2, 2)
    assert math.isnan(detection_metrics(images[1:])["recall"])


def test_pose_errors_symmetry_aware():
    e = pose_errors(
        xy_hat=np.array([[3.0, 4.0]]),
        theta_hat=np.array([math.pi - 0.1]),
        xy=np.array([[0.0, 0.0]]),
        theta=np.array([-0.1]),  # pi apart: no error for an order-2 object
        orders=np.array([2]),
        boxes=np.array([[-2.0, -2.0, 4.0, 2.0]]),  # box centre (1, 0)
    )
    assert e["center_error_px"] == pytest.approx(5.0)
    assert e["box_center_error_px"] == pytest.approx(1.0)
    assert e["theta_error_rad"] == pytest.approx(0.0, abs=1e-12)
